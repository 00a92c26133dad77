#!/usr/bin/env bash
# Runs the compose demo in real containers (scripts/container_demo.sh with podman) on the binaries
# of BUILD_DIR (IMAGE_BUILD=prebuilt: the image's runtime stage, the compose topology, the server
# killed and restarted mid-session), and checks its results file.
# Usage: container_demo_test.sh REPO_ROOT BUILD_DIR
# Exit 0 pass, 1 fail, 77 skipped (podman missing or not root, outside CI; under CI=true that fails).
set -uo pipefail
root="${1:?usage: $0 REPO_ROOT BUILD_DIR}"
build="$(cd "${2:?usage: $0 REPO_ROOT BUILD_DIR}" && pwd)"
fail() { echo "FAIL: $*" >&2; exit 1; }
if ! command -v podman >/dev/null 2>&1 || ! command -v podman-compose >/dev/null 2>&1 || [ "$(id -u)" != 0 ]; then
  [ "${CI:-}" = "true" ] && fail "podman and podman-compose (scripts/install-deps.sh) and root are needed in CI"
  echo "SKIP: podman/podman-compose missing or not root"
  exit 77
fi
out="$build/container-demo"
rm -rf "$out"
IMAGE_BUILD=prebuilt BUILD_DIR="$build" OUT="$out" DEMO_TIMEOUT="${DEMO_TIMEOUT:-900}" \
  bash "$root/scripts/container_demo.sh"
rc=$?
[ -f "$out/results.json" ] || fail "no results file (container_demo.sh exited $rc)"
cat "$out/results.json"
[ "$rc" -eq 0 ] || fail "container_demo.sh exited $rc"
python3 - "$out/results.json" <<'PY' || fail "results do not show a right demo"
import json, sys
r = json.load(open(sys.argv[1]))
assert r["ok"] is True, r
assert r["robots_right"] == r["robots"] == 3, r
assert r["index_from_cache"] == 1 and r["fused_from_snapshot"] == 1, r
assert r["snapshot_robot_voxels"] > 0 and r["prometheus_up"] == 1, r
PY
head -c 64 "$out/fused.bt" | grep -q '# Octomap OcTree binary file' || fail "fused.bt is not an OctoMap binary file"
echo "container demo: 3 robots right, restart from cache and snapshot, Prometheus up"
