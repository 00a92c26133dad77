#!/usr/bin/env bash
# Rendered figures of README.md and docs/ (scripts/figures.py): `list` names each with its committed
# sources and command, `check` re-renders them and exits 1 when the docs differ (CI runs it; it
# re-runs no benchmark), `update` rewrites them.
set -euo pipefail
cd "$(dirname "$0")/.."
# Debian's interpreter where there is one (its python3-matplotlib is what scripts/plot_eval.py uses).
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
exec "$PY" scripts/figures.py "${@:-list}"
