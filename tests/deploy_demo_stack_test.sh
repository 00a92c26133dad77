#!/usr/bin/env bash
# Runs the native demo topology (scripts/demo_stack.sh: server + 2 simulated robots through
# Localize + fused map fetch) on loopback with a small indoor site, and checks what it printed.
# Usage: deploy_demo_stack_test.sh REPO_ROOT BUILD_DIR
set -uo pipefail
root="${1:?usage: $0 REPO_ROOT BUILD_DIR}"
build="${2:?usage: $0 REPO_ROOT BUILD_DIR}"
fail() { echo "FAIL: $*" >&2; exit 1; }
out="$build/deploy-demo-stack"
rm -rf "$out"
log="$build/deploy-demo-stack.log"
BUILD_DIR="$build" SKIP_BUILD=1 SCENE=indoor ROBOTS=2 SCANS=4 OUT="$out" DEMO_TIMEOUT=420 \
  bash "$root/scripts/demo_stack.sh" >"$log" 2>&1
rc=$?
cat "$log"
[ "$rc" -eq 0 ] || fail "demo_stack.sh exited $rc"
grep -q ' SERVING$' "$log" || fail "the server never became SERVING"
for r in 1 2; do
  grep -q "^\[robot-$r\] sub-map of scans " "$log" || fail "robot-$r printed no Localize update"
  grep -q "^\[robot-$r\] final: " "$log" || fail "robot-$r did not finish its session"
done
grep -q 'mapalign_requests_total{code="OK",method="Localize"} 2' "$log" ||
  fail "the server did not count 2 OK Localize sessions"
grep -q '^  mapalign_localize_sessions_in_flight 0$' "$log" ||
  fail "Localize sessions still in flight after both robots finished"
grep -q '^  mapalign_build_info{commit="[0-9a-z]*",version="[0-9.]*"} 1$' "$log" ||
  fail "no mapalign_build_info"
if grep -q '^  octomap ' <<<"$("$build/client/mapalign-client" --help 2>&1)"; then
  [ -s "$out/fused.bt" ] || fail "no fused map written"
  head -c 64 "$out/fused.bt" | grep -q '# Octomap OcTree binary file' || fail "fused.bt is not an OctoMap binary file"
fi
# Nothing left running: the server's port no longer answers.
port="$(cat "$out/server.port")"
if "$build/client/mapalign-client" --server "127.0.0.1:$port" health >/dev/null 2>&1; then
  fail "the server is still running after the script ended"
fi
echo "demo_stack: server + 2 robots + fused map OK"
