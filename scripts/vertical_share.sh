#!/bin/bash
# The vertical share (MapIndexInfo::vertical_share: the share of a map's normals within 30 deg of
# horizontal) of every map the evaluations use, as `mapalign index` reports it with the default
# preset and the working voxel chosen from the map: the maps seen from above (the real airborne
# tile, its photogrammetry-like map, the simulated survey and camera-made sites) and the maps made
# on the ground (the shared KITTI, HDL-400 and 3DMatch clouds, the simulated indoor hall, whose
# drone flies under the roof). One JSON line per map to OUT (default
# docs/results/top-down/vertical-share.jsonl); scripts/vertical_share_table.py renders it.
#
# The simulated maps come from scripts/crossview_eval.sh (runs/crossview) and
# scripts/calibration_eval.sh (runs/calibration); a map that is missing is reported and skipped.
#
# usage: bash scripts/vertical_share.sh [OUT]   (env: BUILD_DIR, SHARED)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-docs/results/top-down/vertical-share.jsonl}
BUILD_DIR=${BUILD_DIR:-build}
SHARED=${SHARED:-../shared/data}
TOOL="$BUILD_DIR/tools/mapalign"
# name, kind (how the map was made), path
MAPS=(
  "tile|seen from above: airborne LiDAR|runs/crossview/lidar-1/map.pcd"
  "photo-2|seen from above: photogrammetry-like (the tile)|runs/crossview/photo-2/map.pcd"
  "photo-3|seen from above: photogrammetry-like (the tile)|runs/crossview/photo-3/map.pcd"
  "als-4|seen from above: airborne LiDAR (simulated)|runs/crossview/als-4/map.pcd"
  "synthetic-1|seen from above: camera-made (simulated)|runs/crossview/synthetic-1/map.pcd"
  "outdoor-4|seen from above: camera-made (simulated)|runs/calibration/outdoor-4/map.pcd"
  "outdoor-5|seen from above: camera-made (simulated)|runs/calibration/outdoor-5/map.pcd"
  "indoor-4|made on the ground: camera-made hall (simulated)|runs/calibration/indoor-4/map.pcd"
  "indoor-5|made on the ground: camera-made hall (simulated)|runs/calibration/indoor-5/map.pcd"
  "kitti00|made on the ground: LiDAR scan|$SHARED/kitti00/000000.pcd"
  "hdl400|made on the ground: LiDAR map|$SHARED/hdl400/target.ply"
  "3dmatch|made on the ground: RGB-D fragment|$SHARED/3dmatch-redkitchen/cloud_bin_0.ply"
)
mkdir -p "$(dirname "$OUT")"
: >"$OUT"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
version=$("$TOOL" --version)
for m in "${MAPS[@]}"; do
  IFS='|' read -r name kind path <<<"$m"
  if [ ! -f "$path" ]; then
    echo "missing, skipped: $path" >&2
    continue
  fi
  line=$("$TOOL" index --map "$path" --out "$tmp/map.idx" 2>/dev/null | grep '^indexed')
  python3 - "$name" "$kind" "$path" "$version" "$line" >>"$OUT" <<'PY'
import json, re, sys
name, kind, path, version, line = sys.argv[1:]
share = float(re.search(r"vertical share ([0-9.]+)", line).group(1))
voxel = float(re.search(r"after voxel ([0-9.]+) m", line).group(1))
points = int(re.search(r"indexed ([0-9]+) points", line).group(1))
print(json.dumps({"map": name, "kind": kind, "path": path, "points": points, "voxel": voxel,
                  "vertical_share": share, "top_down": "seen from above: the grid alone" in line,
                  "version": version}))
PY
  echo "$name: $line" >&2
done
