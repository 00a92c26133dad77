#!/usr/bin/env bash
# The main job: install, build, and run the demo on built-in (synthesised) data.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
./build/tools/mapalign demo "$@"
