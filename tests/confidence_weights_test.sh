#!/bin/bash
# The confidence model in the code is the one the committed calibration runs give:
# HypothesisParams::confidence_weights (core/pipeline/options.h) must equal what
# `scripts/fit_confidence.py docs/results/calibration --cpp` fits from them.
# usage: confidence_weights_test.sh PYTHON SOURCE_DIR   (exit 77: skipped, numpy missing outside CI)
set -euo pipefail
py=$1
src=$2
if ! "$py" -c 'import numpy' 2> /dev/null; then
  [ -n "${CI:-}" ] && { echo "numpy missing (scripts/install-deps.sh installs python3-numpy)"; exit 1; }
  echo "skipped: numpy missing for $py"
  exit 77
fi
fitted=$("$py" "$src/scripts/fit_confidence.py" "$src/docs/results/calibration" --cpp)
code=$(tr -d '\n' < "$src/core/pipeline/options.h" |
  sed -n 's/.*confidence_weights = \({[^}]*}\).*/\1/p' | tr -s ' ' | sed 's/{ /{/')
if [ "$fitted" != "$code" ]; then
  echo "options.h has $code; the committed calibration runs fit $fitted"
  exit 1
fi
echo "confidence weights match the committed fit: $code"
