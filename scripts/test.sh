#!/usr/bin/env bash
# Install, build and run every test. With CI=true, tests that need ../shared/data fail when it is
# missing instead of skipping.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
ctest --test-dir build --output-on-failure -j 2 --timeout 600
