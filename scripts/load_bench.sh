#!/usr/bin/env bash
# The load table of docs/benchmarks.md: mapalign-load against a real mapalign-server on
# loopback for every concurrency C and sub-map size, one server start per cell (warm from the
# feature cache) so that its peak memory (VmHWM) is the cell's own.
#   bash scripts/load_bench.sh            # ~10 min on 2 cores; writes out/load-bench/{table.md,*.json}
# Site: `mapalign simulate --scene outdoor` (617k-point UAV map, 50 LiDAR scans of ~11.5k points,
# 0.8 m apart). A sub-map is a robot's first K scans accumulated as it would send them
# (`mapalign submap`, no voxel filter): K = 1, 5, 20 gives ~10k, ~49k, ~200k points. Answers are
# judged against the run's truth (1 m / 5 deg).
# Environment: BUILD_DIR (build), OUT (out/load-bench), CONCURRENCY ("1 2 4 8 16"),
# SCANS ("1 5 20"), CELL_SECONDS (30: calls are issued for this long, then drained),
# VOXEL (0.5), WORKERS (server --workers, default 2), QUEUE (server --max-queue, default 8).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR="${BUILD_DIR:-build}"
OUT="${OUT:-out/load-bench}"
CONCURRENCY="${CONCURRENCY:-1 2 4 8 16}"
SCANS="${SCANS:-1 5 20}"
CELL_SECONDS="${CELL_SECONDS:-30}"
VOXEL="${VOXEL:-0.5}"
WORKERS="${WORKERS:-2}"
QUEUE="${QUEUE:-8}"
SERVER="$BUILD_DIR/server/mapalign-server"
LOAD="$BUILD_DIR/client/mapalign-load"
TOOL="$BUILD_DIR/tools/mapalign"
for b in "$SERVER" "$LOAD" "$TOOL"; do
  [ -x "$b" ] || { echo "load_bench: $b not built (bash scripts/build.sh)" >&2; exit 2; }
done
mkdir -p "$OUT"
pid=""
cleanup() { [ -n "$pid" ] && kill "$pid" 2> /dev/null && wait "$pid" 2> /dev/null; true; }
trap cleanup EXIT

[ -f "$OUT/run/manifest.json" ] ||
  "$TOOL" simulate --scene outdoor --seed 1 --scans 50 --out "$OUT/run" > /dev/null
for K in $SCANS; do
  [ -f "$OUT/submap-$K.pcd" ] || "$TOOL" submap --run "$OUT/run/manifest.json" --scans "$K" \
    --out "$OUT/submap-$K.pcd" --truth-out "$OUT/truth.json" > "$OUT/submap-$K.txt"
done

start_server() {
  rm -f "$OUT/port"
  "$SERVER" --listen 127.0.0.1:0 --port-file "$OUT/port" --insecure --map "site=$OUT/run/map.pcd" \
    --voxel-size "$VOXEL" --cache-dir "$OUT/cache" --workers "$WORKERS" --max-queue "$QUEUE" \
    --log-level warn 2>> "$OUT/server.log" &
  pid=$!
  for _ in $(seq 600); do [ -s "$OUT/port" ] && break; sleep 0.1; done
  [ -s "$OUT/port" ] || { echo "load_bench: the server did not start" >&2; tail "$OUT/server.log"; exit 1; }
}
stop_server() { kill -TERM "$pid"; wait "$pid" || true; pid=""; }

echo "load_bench: $(nproc) cores, $(awk '/MemTotal/ {printf "%.0f GiB", $2 / 1048576}' /proc/meminfo);" \
  "server --workers $WORKERS --max-queue $QUEUE --voxel-size $VOXEL; $CELL_SECONDS s a cell"
start_server  # the first start builds the feature cache; later ones load it
"$LOAD" --server "127.0.0.1:$(cat "$OUT/port")" --map-id site --wait-ready 300 --requests 1 --quiet \
  --submap "$OUT/submap-${SCANS%% *}.pcd" --json "$OUT/warmup.json"
stop_server
for K in $SCANS; do
  for C in $CONCURRENCY; do
    start_server
    port=$(cat "$OUT/port")
    "$LOAD" --server "127.0.0.1:$port" --map-id site --wait-ready 300 --concurrency "$C" \
      --duration "$CELL_SECONDS" --submap "$OUT/submap-$K.pcd" \
      --truth "$OUT/truth.json" --json "$OUT/cell-$K-$C.json" --quiet
    hwm=$(awk '/VmHWM/ {print $2}' "/proc/$pid/status")
    echo "{\"server_vmhwm_kib\": $hwm}" > "$OUT/mem-$K-$C.json"
    stop_server
    echo "load_bench: K=$K C=$C done (server peak $((hwm / 1024)) MiB)"
  done
done

python3 - "$OUT" "$SCANS" "$CONCURRENCY" > "$OUT/table.md" <<'PY'
import json, sys
out, scans, conc = sys.argv[1], sys.argv[2].split(), sys.argv[3].split()
print("| sub-map (scans, points) | C | calls OK | rejected (RESOURCE_EXHAUSTED) | other errors | OK/s | p50 OK [ms] | p99 OK [ms] | right answers | server peak RSS [MiB] |")
print("|---|---|---|---|---|---|---|---|---|---|")
for k in scans:
    p = json.load(open(f"{out}/cell-{k}-{conc[0]}.json"))["submap_points"][0]
    for c in conc:
        j = json.load(open(f"{out}/cell-{k}-{c}.json"))
        m = json.load(open(f"{out}/mem-{k}-{c}.json"))
        codes = j.get("status_codes", {})
        ok = codes.get("OK", 0)
        rej = codes.get("RESOURCE_EXHAUSTED", 0)
        other = sum(v for k, v in codes.items() if k not in ("OK", "RESOURCE_EXHAUSTED"))
        lat = j.get("latency_ms_by_status", {}).get("OK", {})
        truth = j.get("truth", {})
        right = f"{truth.get('correct', '?')}/{truth.get('judged', '?')}" if truth else "-"
        rate = ok / j["wall_s"] if j.get("wall_s") else 0.0
        print(f"| {k}, {p} | {c} | {ok} | {rej} | {other} | {rate:.2f} | {lat.get('p50', float('nan')):.0f} | "
              f"{lat.get('p99', float('nan')):.0f} | {right} | {m['server_vmhwm_kib'] / 1024:.0f} |")
PY
cat "$OUT/table.md"
