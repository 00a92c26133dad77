#!/usr/bin/env bash
# CTest python_client_test: python/tests (pytest) against the built server, client and tool.
# Usage: python_client_test.sh PYTHON SOURCE_DIR BUILD_DIR SERVER CLIENT TOOL
# Exit 77 (skipped) when Debian's python3-grpcio, python3-protobuf, python3-numpy or python3-pytest
# is missing outside CI; under CI=true that fails instead.
set -euo pipefail
py=$1 src=$2 build=$3
export MAPALIGN_SERVER=$4 MAPALIGN_CLIENT=$5 MAPALIGN_TOOL=$6
if ! "$py" -c "import grpc, google.protobuf, numpy, pytest" 2> /dev/null; then
  echo "python_client_test: $py lacks grpc, protobuf, numpy or pytest (scripts/install-deps.sh)"
  [ -n "${CI:-}" ] && exit 1
  exit 77
fi
export PYTHONPATH="$build/python:$src/python${PYTHONPATH:+:$PYTHONPATH}"
cd "$build"
exec "$py" -m pytest -q -p no:cacheprovider "$src/python/tests"
