#!/usr/bin/env bash
# The main job: install, build, register a synthesised sub-map offline (mapalign demo), then run
# the ground-station topology on loopback: a server and simulated robots localising through it,
# the fused map written to out/demo-stack (scripts/demo_stack.sh; DEMO_STACK=0 skips it).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
./build/tools/mapalign demo "$@"
if [ "${DEMO_STACK:-1}" != 0 ]; then
  SKIP_BUILD=1 bash scripts/demo_stack.sh
fi
