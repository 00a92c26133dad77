#!/usr/bin/env bash
# The tables of README.md and docs/ (scripts/figures.py): `list` names each rendered figure with its
# committed sources and command, then the reference tables (marked `<!-- table: reference -->`,
# no measurements); `check` re-renders the figures and scans the reference tables, and exits 1 when
# a figure differs or a reference table quotes a measured figure (`check --strict`: also when a
# table is neither; CI runs it; it re-runs no benchmark); `update` rewrites the figures.
set -euo pipefail
cd "$(dirname "$0")/.."
# Debian's interpreter where there is one (its python3-matplotlib is what scripts/plot_eval.py uses).
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
exec "$PY" scripts/figures.py "${@:-list}"
