#!/bin/bash
# The cross-view evaluation (docs/evaluation.md): ground LiDAR runs over a real airborne tile,
# registered into the tile itself (airborne LiDAR), into a photogrammetry-like map of it, and into
# synthetic aerial sites (the outdoor site's camera-made map, and the same site surveyed by
# airborne LiDAR: "als", a seed the confidence model's fit never saw); the default against the
# same preset without the grid search; then negatives (sub-maps registered into another site's
# map).
# Raw results go to OUT (default docs/eval/crossview); scripts/crossview_table.py renders them.
#
# The same sub-maps then go to the paper's 11 presets (OUT-presets/, PRESETS=0 skips) and to the
# tuned Open3D peer (OUT-peer/, bench/peer_eval.cc from BENCH_DIR, a build with
# MAPALIGN_BUILD_PEER_BENCH=ON; PEER=0 skips).
#
# usage: bash scripts/crossview_eval.sh [OUT]   (env: SEEDS_LIDAR, SEEDS_PHOTO, TRIALS, CONFIGS,
#        BUILD_DIR, BENCH_DIR, RUNS_DIR, PRESETS, PEER)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-docs/eval/crossview}
BUILD_DIR=${BUILD_DIR:-build}
RUNS_DIR=${RUNS_DIR:-runs/crossview}
SEEDS_LIDAR=${SEEDS_LIDAR:-"1 2 3 4 5 6"}
SEEDS_PHOTO=${SEEDS_PHOTO:-"1 2 3"}
TRIALS=${TRIALS:-2}
CONFIGS=${CONFIGS:-default,default+nogrid}
TILE=${TILE:-../shared/data/aerial/autzen_trim.las}
PRESETS=${PRESETS:-1}
PEER=${PEER:-1}
BENCH_DIR=${BENCH_DIR:-build-bench}
TOOL="$BUILD_DIR/tools/mapalign"
PEER_EVAL="$BENCH_DIR/bench/mapalign_peer_eval"
PAPER_PRESETS=fpfh,fpfh-gr,fpfh-fgr,fpfh-fgr-gr,shot,shot-gr,shot-fgr,shot-fgr-gr,fpfh-seg,shot-seg,esf-seg
[ -x "$TOOL" ] || { echo "build first: $TOOL missing" >&2; exit 2; }
if [ "$PEER" = 1 ] && [ ! -x "$PEER_EVAL" ]; then
  echo "the Open3D peer needs $PEER_EVAL (MAPALIGN_DEPS=bench bash scripts/install-deps.sh, then" \
    "a build with -DMAPALIGN_BUILD_PEER_BENCH=ON in $BENCH_DIR), or PEER=0" >&2
  exit 2
fi
[ -f "$TILE" ] || { echo "tile missing: $TILE" >&2; exit 2; }
mkdir -p "$OUT" "$RUNS_DIR"

# Every sub-map: an unknown yaw and a tilt of up to 10 deg (a ground robot's frame), 20 m shifts;
# k = 1, 11, 21, 31, 40 scans (0.8 m apart), the full map (the "complex" set-up).
eval_run() {  # name manifest
  "$TOOL" eval --run "$2" --presets "$CONFIGS" --max-scans 40 --k-step 10 --trials "$TRIALS" \
    --setups complex --max-tilt 10 --out "$OUT/$1" --quiet
  if [ "$PRESETS" = 1 ]; then
    "$TOOL" eval --run "$2" --presets "$PAPER_PRESETS" --max-scans 40 --k-step 10 \
      --trials "$TRIALS" --setups complex --max-tilt 10 --out "$OUT-presets/$1" --quiet
  fi
  if [ "$PEER" = 1 ]; then
    "$PEER_EVAL" --run "$2" --max-scans 40 --k-step 10 --trials "$TRIALS" --max-tilt 10 \
      --out "$OUT-peer/$1" 2> /dev/null
  fi
}

for s in $SEEDS_LIDAR; do
  run="$RUNS_DIR/lidar-$s"
  [ -f "$run/manifest.json" ] || "$TOOL" simulate --scene tile --tile "$TILE" --tile-units feet \
    --tile-scene 3d --lidar hdl32 --seed "$s" --scans 40 --out "$run"
  eval_run "lidar-$s" "$run/manifest.json"
done
for s in $SEEDS_PHOTO; do
  run="$RUNS_DIR/photo-$s"
  [ -f "$run/manifest.json" ] || "$TOOL" simulate --scene tile --tile "$TILE" --tile-units feet \
    --tile-scene 3d --lidar os64 --uav-map photogrammetry --seed "$s" --scans 40 --out "$run"
  eval_run "photo-$s" "$run/manifest.json"
done
run="$RUNS_DIR/synthetic-1"
[ -f "$run/manifest.json" ] || "$TOOL" simulate --scene outdoor --seed 1 --scans 40 --out "$run"
eval_run synthetic-1 "$run/manifest.json"
run="$RUNS_DIR/als-4"
[ -f "$run/manifest.json" ] ||
  "$TOOL" simulate --scene outdoor --uav-map lidar --seed 4 --scans 40 --out "$run"
eval_run als-4 "$run/manifest.json"

# Negatives: 20-scan sub-maps of the tile runs into the synthetic site's map, and the synthetic
# run's into the tile: any answer is wrong, so none may be confident.
neg="$OUT/negatives.csv"
echo "submap,map,hypotheses,best_confidence" > "$neg"
negative() {  # run-dir map-file label
  local sub="$RUNS_DIR/neg-$3.pcd"
  "$TOOL" submap --run "$1/manifest.json" --out "$sub" --scans 20 --voxel-size 0.1 > /dev/null
  "$TOOL" register --map "$2" --submap "$sub" --json --min-confidence 0 |
    python3 -c 'import json,sys; h=json.load(sys.stdin)["hypotheses"]; print(len(h), max([x["confidence"] for x in h], default=0))' |
    { read -r n c; echo "$3,$(basename "$(dirname "$2")"),$n,$c" >> "$neg"; }
}
for s in $SEEDS_LIDAR; do negative "$RUNS_DIR/lidar-$s" "$RUNS_DIR/synthetic-1/map.pcd" "lidar-$s"; done
for s in $SEEDS_PHOTO; do negative "$RUNS_DIR/photo-$s" "$RUNS_DIR/synthetic-1/map.pcd" "photo-$s"; done
negative "$RUNS_DIR/synthetic-1" "$RUNS_DIR/lidar-1/map.pcd" "synthetic-1"
negative "$RUNS_DIR/synthetic-1" "$RUNS_DIR/photo-1/map.pcd" "synthetic-1-photo"
negative "$RUNS_DIR/als-4" "$RUNS_DIR/lidar-1/map.pcd" "als-4"
with=()
[ -d "$OUT-presets" ] && with+=(--with "$OUT-presets")
[ -d "$OUT-peer" ] && with+=(--with "$OUT-peer")
python3 scripts/crossview_table.py "$OUT" "${with[@]}"
