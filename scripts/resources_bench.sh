#!/usr/bin/env bash
# Peak resident memory of mapalign-server holding the simulated outdoor map (docs/deployment.md,
# Resources): a cold start (reads the map, builds its index, writes the cache) and a warm start
# (reads the index from the cache), each read from /proc/PID/status (VmHWM, VmRSS) once health is
# SERVING; the commit, date and machine go with them.
#   bash scripts/resources_bench.sh   # ~15 s on 2 cores; writes docs/results/resources/server-rss.json
# scripts/resources_table.py renders it. Environment: BUILD_DIR (build), WORK (out/resources),
# OUT (docs/results/resources/server-rss.json).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR="${BUILD_DIR:-build}"
WORK="${WORK:-out/resources}"
OUT="${OUT:-docs/results/resources/server-rss.json}"
SERVER="$BUILD_DIR/server/mapalign-server"
CLIENT="$BUILD_DIR/client/mapalign-client"
TOOL="$BUILD_DIR/tools/mapalign"
for b in "$SERVER" "$CLIENT" "$TOOL"; do
  [ -x "$b" ] || { echo "resources_bench: $b not built (bash scripts/build.sh)" >&2; exit 2; }
done
FLAGS=(--voxel-size 0.25 --workers 2 --threads 1 --log-level warn)
rm -rf "$WORK/cache"
mkdir -p "$WORK" "$(dirname "$OUT")"
pid=""
cleanup() { [ -n "$pid" ] && kill "$pid" 2> /dev/null && wait "$pid" 2> /dev/null; true; }
trap cleanup EXIT
[ -f "$WORK/run/manifest.json" ] ||
  "$TOOL" simulate --scene outdoor --seed 1 --scans 50 --out "$WORK/run" > /dev/null
points=$(awk '/^POINTS/ {print $2; exit}' "$WORK/run/map.pcd")

# One start to READY: prints "PHASE READY_SECONDS VMHWM_KB VMRSS_KB", then stops the server.
start() {
  rm -f "$WORK/port"
  local t0 t1
  t0=$(date +%s.%N)
  "$SERVER" --listen 127.0.0.1:0 --port-file "$WORK/port" --insecure --map "site=$WORK/run/map.pcd" \
    --cache-dir "$WORK/cache" "${FLAGS[@]}" 2>> "$WORK/server.log" &
  pid=$!
  for _ in $(seq 1200); do
    [ -s "$WORK/port" ] && "$CLIENT" --server "127.0.0.1:$(cat "$WORK/port")" health > /dev/null 2>&1 && break
    sleep 0.1
  done
  "$CLIENT" --server "127.0.0.1:$(cat "$WORK/port")" health > /dev/null 2>&1 ||
    { echo "resources_bench: the server did not become SERVING" >&2; exit 1; }
  t1=$(date +%s.%N)
  echo "$1 $(awk -v a="$t0" -v b="$t1" 'BEGIN {printf "%.2f", b - a}') $(awk '/^VmHWM/ {print $2}' /proc/$pid/status)" \
    "$(awk '/^VmRSS/ {print $2}' /proc/$pid/status)"
  kill -TERM "$pid"; wait "$pid" || true; pid=""
}
cold=$(start cold)
warm=$(start warm)

/usr/bin/python3 - "$OUT" "$points" "$cold" "$warm" "$SERVER --map site=map.pcd --cache-dir DIR ${FLAGS[*]}" <<'EOF'
import json, os, subprocess, sys, datetime
out, points, cold, warm, command = sys.argv[1:6]
git = lambda *a: subprocess.run(["git", *a], capture_output=True, text=True).stdout.strip()
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "")
mem = next(int(l.split()[1]) for l in open("/proc/meminfo") if l.startswith("MemTotal"))
phases = []
for line in (cold, warm):
    name, secs, hwm, rss = line.split()
    phases.append({"phase": name, "ready_seconds": round(float(secs), 1), "vmhwm_kb": int(hwm),
                   "vmrss_kb": int(rss)})
doc = {"format": "mapalign-server-rss", "commit": git("rev-parse", "--short", "HEAD"),
       "tree_dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
       "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
       "machine": {"nproc": os.cpu_count(), "cpu": cpu, "mem_gib": round(mem / 1048576),
                   "loadavg_1min": float(open("/proc/loadavg").read().split()[0])},
       "map": "mapalign simulate --scene outdoor --seed 1 --scans 50: map.pcd", "map_points": int(points),
       "command": command, "phases": phases}
with open(out, "w") as f:
    json.dump(doc, f, indent=1)
    f.write("\n")
print(f"resources_bench: wrote {out}")
EOF
