#!/bin/bash
# The working voxel chosen from the map (ChooseVoxelSize) against the fixed 0.25 m it replaced as
# `mapalign register`'s default: the shared recorded pairs and the simulated maps, each registered
# with no flag but the voxel (`--voxel-size 0.25`: before; none: the voxel chosen from the map).
# Raw results: OUT (default docs/results/voxel/defaults.json); scripts/voxel_table.py renders them.
#
# usage: bash scripts/voxel_defaults.sh [OUT]   (env: BUILD_DIR, RUNS_DIR, DATA)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-docs/results/voxel/defaults.json}
BUILD_DIR=${BUILD_DIR:-build}
RUNS_DIR=${RUNS_DIR:-runs/voxel}
DATA=${DATA:-../shared/data}
TOOL="$BUILD_DIR/tools/mapalign"
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
[ -x "$TOOL" ] || { echo "build first: $TOOL missing" >&2; exit 2; }
[ -d "$DATA" ] || { echo "data missing: $DATA" >&2; exit 2; }
mkdir -p "$(dirname "$OUT")" "$RUNS_DIR"
rows="$RUNS_DIR/rows.jsonl"
: > "$rows"

# One registration: name, map, sub-map, truth file (4x4 T_map_submap), success bounds, extra args.
one() {
  local name=$1 map=$2 sub=$3 truth=$4 max_t=$5 max_r=$6
  shift 6
  for mode in before after; do
    local voxel_args=()
    [ "$mode" = before ] && voxel_args=(--voxel-size 0.25)
    local json="$RUNS_DIR/$name-$mode.json"
    "$TOOL" register --map "$map" --submap "$sub" --json --min-confidence 0 "${voxel_args[@]}" \
      "$@" > "$json"
    "$PY" - "$name" "$mode" "$json" "$truth" "$max_t" "$max_r" "$map" "$sub" >> "$rows" <<'EOF'
import json, math, sys
import numpy as np
name, mode, path, truth, max_t, max_r, map_file, sub_file = sys.argv[1:]
r = json.load(open(path))
with open(truth) as f:
    text = f.read().strip()
if text.startswith("{"):
    T = np.array(json.loads(text)["T_map_submap"], dtype=float).reshape(4, 4)
else:
    T = np.array([float(x) for x in text.split()]).reshape(4, 4)
row = {"pair": name, "mode": mode, "map": map_file, "submap": sub_file,
       "voxel_m": r["voxel_size"], "hypotheses": len(r["hypotheses"]),
       "total_ms": r["timings_ms"]["total"], "max_t_m": float(max_t), "max_r_deg": float(max_r)}
if r["hypotheses"]:
    h = r["hypotheses"][0]
    E = np.array(h["T_map_submap"], dtype=float).reshape(4, 4)
    D = np.linalg.inv(T) @ E
    row["e_t_m"] = float(np.linalg.norm(E[:3, 3] - T[:3, 3]))
    row["e_r_deg"] = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(D[:3, :3]) - 1) / 2))))
    row["probability"] = h["confidence"]
    row["success"] = row["e_t_m"] <= float(max_t) and row["e_r_deg"] <= float(max_r)
else:
    row["success"] = False
print(json.dumps(row))
EOF
  done
}

# The shared recorded pairs (bounds as tests/real_data_test.cc's, loosened to the paper's 3 m /
# 5 deg only where a coarse answer is what is asked of a global registration).
one 3dmatch-redkitchen "$DATA/3dmatch-redkitchen/cloud_bin_0.ply" \
  "$DATA/3dmatch-redkitchen/cloud_bin_4.ply" "$DATA/3dmatch-redkitchen/T_0_4.txt" 0.3 5
one kitti00 "$DATA/kitti00/000000.pcd" "$DATA/kitti00/000001.pcd" "$DATA/kitti00/T_0_1.txt" 2 5
one hdl400 "$DATA/hdl400/target.ply" "$DATA/hdl400/source.ply" "$DATA/hdl400/T_target_source.txt" 0.5 2

# Simulated maps: a 20-scan sub-map of a synthetic site (outdoor scene) and of ground runs over
# the real tile (into the tile itself and into its photogrammetry-like map), 3 m / 5 deg.
sim_pair() {  # name simulate-args...
  local name=$1
  shift
  local run="$RUNS_DIR/$name"
  [ -f "$run/manifest.json" ] || "$TOOL" simulate "$@" --scans 20 --out "$run" > /dev/null
  "$TOOL" submap --run "$run/manifest.json" --scans 20 --voxel-size 0.1 --out "$run/sub20.pcd" \
    --truth-out "$run/sub20-truth.json" > /dev/null
  one "$name" "$run/map.pcd" "$run/sub20.pcd" "$run/sub20-truth.json" 3 5
}
TILE="$DATA/aerial/autzen_trim.las"
for s in 1 2 3; do sim_pair "synthetic-$s" --scene outdoor --seed "$s"; done
for s in 1 2 5; do
  sim_pair "tile-lidar-$s" --scene tile --tile "$TILE" --tile-units feet --tile-scene 3d \
    --lidar hdl32 --seed "$s"
done
sim_pair tile-photo-1 --scene tile --tile "$TILE" --tile-units feet --tile-scene 3d --lidar os64 \
  --uav-map photogrammetry --seed 1

"$PY" - "$rows" "$OUT" <<'EOF'
import json, os, platform, subprocess, sys, datetime
rows = [json.loads(l) for l in open(sys.argv[1])]
commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
# Changes to what the build compiles (docs may be edited while this runs).
dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "core",
                             "server", "client", "tools", "proto", "CMakeLists.txt"],
                            capture_output=True, text=True).stdout.strip())
meta = {"commit": commit, "tree_dirty": dirty,
        "date": datetime.datetime.utcnow().strftime("%Y-%m-%dT%H:%M:%SZ"),
        "nproc": os.cpu_count(), "loadavg_1min": os.getloadavg()[0],
        "command": "bash scripts/voxel_defaults.sh"}
json.dump({"meta": meta, "rows": rows}, open(sys.argv[2], "w"), indent=1)
print(f"{len(rows)} registrations -> {sys.argv[2]}")
EOF
"$PY" scripts/voxel_table.py "$OUT"
