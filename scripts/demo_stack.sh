#!/usr/bin/env bash
# The docker-compose topology natively on loopback: one mapalign-server, ROBOTS simulated robots
# replaying UGV runs through Localize (their T_map_odom hypotheses are printed as they arrive,
# prefixed by the robot's name), then the fused map is fetched and the server's metrics summarised.
# Bounded in time (DEMO_TIMEOUT seconds); every process it starts is stopped on exit (trap).
#
#   bash scripts/demo_stack.sh                 # builds if needed; output under out/demo-stack
#   ROBOTS=2 SCANS=15 SCENE=indoor bash scripts/demo_stack.sh
#
# Environment: BUILD_DIR (default build), OUT (default out/demo-stack), SCENE (outdoor|indoor,
# default outdoor), ROBOTS (1-3, default 3), SCANS (scans per robot, default 50), SEED (default 1),
# VOXEL (the server's working voxel [m], default 0.5 as in docs/evaluation.md), DRIFT (odometry
# drift T,YAW per metre, default 0,0: perfect odometry; 0.01,0.05 shows drift costing answers),
# DEMO_TIMEOUT (default 900 s for the whole run), SKIP_BUILD=1 (use the binaries as they are).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR="${BUILD_DIR:-build}"
OUT="${OUT:-out/demo-stack}"
SCENE="${SCENE:-outdoor}"
ROBOTS="${ROBOTS:-3}"
SCANS="${SCANS:-50}"
VOXEL="${VOXEL:-0.5}"
DRIFT="${DRIFT:-0,0}"
SEED="${SEED:-1}"
DEMO_TIMEOUT="${DEMO_TIMEOUT:-900}"
case "$ROBOTS" in 1|2|3) ;; *) echo "demo_stack: ROBOTS must be 1-3" >&2; exit 2 ;; esac
case "$SCENE" in outdoor|indoor) ;; *) echo "demo_stack: SCENE must be outdoor or indoor" >&2; exit 2 ;; esac

SERVER="$BUILD_DIR/server/mapalign-server"
CLIENT="$BUILD_DIR/client/mapalign-client"
TOOL="$BUILD_DIR/tools/mapalign"
if [ "${SKIP_BUILD:-0}" != 1 ] && { [ ! -x "$SERVER" ] || [ ! -x "$CLIENT" ] || [ ! -x "$TOOL" ]; }; then
  bash scripts/install-deps.sh
  bash scripts/build.sh
fi
for b in "$SERVER" "$CLIENT" "$TOOL"; do
  [ -x "$b" ] || { echo "demo_stack: $b not built" >&2; exit 2; }
done

say() { printf '\n== %s\n' "$*"; }
pids=()
cleanup() {
  local rc=$?
  trap - EXIT INT TERM
  # Robots first, then the server (SIGTERM: it drains in-flight calls and saves the fused map).
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
    kill -TERM "${pids[$i]}" 2>/dev/null || true
  done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
  exit "$rc"
}
trap cleanup EXIT
trap 'echo "demo_stack: interrupted" >&2; exit 130' INT TERM
deadline=$(( $(date +%s) + DEMO_TIMEOUT ))
left() { echo $(( deadline - $(date +%s) )); }

mkdir -p "$OUT"
# 1. The site: one seed, so one UAV map; robot k starts (k-1) x 45 m along the path (indoor: 20 m).
step=45; [ "$SCENE" = indoor ] && step=20
say "simulating the $SCENE site and $ROBOTS UGV runs ($SCANS scans each) in $OUT"
for ((r = 1; r <= ROBOTS; r++)); do
  run="$OUT/run-$r"
  params="$SCENE $SEED $SCANS $DRIFT $(( (r - 1) * step ))"
  if [ ! -f "$run/manifest.json" ] || [ "$(cat "$run/.params" 2>/dev/null)" != "$params" ]; then
    rm -rf "$run"
    "$TOOL" simulate --scene "$SCENE" --seed "$SEED" --scans "$SCANS" --drift "$DRIFT" \
      --start $(( (r - 1) * step )) --out "$run"
    echo "$params" > "$run/.params"
  fi
done

# 2. The server on a free loopback port (the kernel picks it; --port-file tells us which).
port_file="$OUT/server.port"
metrics_port="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
rm -f "$port_file"
server_args=(--listen 127.0.0.1:0 --port-file "$port_file" --metrics "127.0.0.1:$metrics_port"
             --map "site=$OUT/run-1/map.pcd" --cache-dir "$OUT/cache" --workers 2 --max-queue 8
             --voxel-size "$VOXEL")
# Plaintext without tokens is only for loopback, and the server requires saying so.
server_args+=(--insecure)
say "starting mapalign-server (log: $OUT/server.log)"
"$SERVER" "${server_args[@]}" 2>"$OUT/server.log" &
pids+=($!)
server_pid=$!
for _ in $(seq 600); do
  [ -s "$port_file" ] && break
  kill -0 "$server_pid" 2>/dev/null || { cat "$OUT/server.log" >&2; echo "demo_stack: server died" >&2; exit 1; }
  sleep 0.1
done
[ -s "$port_file" ] || { echo "demo_stack: server did not bind" >&2; exit 1; }
addr="127.0.0.1:$(cat "$port_file")"
echo "server at $addr, metrics at http://127.0.0.1:$metrics_port/metrics"
printf 'waiting for the map index (cold start builds it, then it is cached in %s)' "$OUT/cache"
until "$CLIENT" --server "$addr" health >/dev/null 2>&1; do
  [ "$(left)" -gt 0 ] || { echo; echo "demo_stack: server not SERVING in time" >&2; exit 1; }
  kill -0 "$server_pid" 2>/dev/null || { echo; tail -5 "$OUT/server.log" >&2; exit 1; }
  printf '.'; sleep 1
done
echo " SERVING"
"$CLIENT" --server "$addr" maps

# 3. The robots, concurrently; each prints its hypotheses as the server streams them.
say "$ROBOTS robots replay their runs through Localize"
robot_pids=()
for ((r = 1; r <= ROBOTS; r++)); do
  ( "$CLIENT" --server "$addr" localize --map-id site --run "$OUT/run-$r/manifest.json" \
      --max-scans "$SCANS" 2>&1 | sed -u "s/^/[robot-$r] /" ) &
  pids+=($!)
  robot_pids+=($!)
done
failed=0
for p in "${robot_pids[@]}"; do
  # Bounded: a watchdog stops the robots when the demo's time is up.
  while kill -0 "$p" 2>/dev/null; do
    if [ "$(left)" -le 0 ]; then
      echo "demo_stack: time is up (DEMO_TIMEOUT=$DEMO_TIMEOUT s): stopping the robots" >&2
      pkill -TERM -P "$p" 2>/dev/null || true
      kill -TERM "$p" 2>/dev/null || true
      failed=1
      break
    fi
    sleep 1
  done
  wait "$p" || failed=1
done

# 4. The fused OctoMap (robots' accepted scans on top of the UAV map), its traversability grid
# and a top-down render by source (UAV blue, robot orange).
say "fused map"
"$CLIENT" --server "$addr" octomap --map-id site --out "$OUT/fused.bt" || failed=1
"$CLIENT" --server "$addr" traversability --map-id site --png "$OUT/traversability.png" \
  --source-png "$OUT/sources.png" || failed=1
ls -l "$OUT/fused.bt" "$OUT/traversability.png" "$OUT/sources.png" 2>/dev/null || true

# 5. What the server counted (Prometheus text format).
say "server metrics (server/README.md#metrics)"
python3 - "$metrics_port" <<'EOF' || true
import sys, urllib.request
text = urllib.request.urlopen(f"http://127.0.0.1:{sys.argv[1]}/metrics", timeout=5).read().decode()
shown = ("mapalign_build_info", "mapalign_requests_total", "mapalign_localize_sessions_in_flight",
         "mapalign_index_cache_", "mapalign_answer_confidence_ratio_count",
         "mapalign_answers_without_hypothesis_total")
for line in text.splitlines():
    if line.startswith(shown):
        print(" ", line)
EOF
say "done: outputs in $OUT (server log: $OUT/server.log)"
exit "$failed"
