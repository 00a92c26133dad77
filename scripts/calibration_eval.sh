#!/bin/bash
# The runs behind the confidence model (RankHypotheses): per-hypothesis evidence with its truth, from
# `mapalign eval` of the default preset. Two sets, kept apart:
#   fit:  the simulated accident sites only (outdoor and indoor, seeds 1-3; the outdoor site also
#         with an airborne LiDAR survey as its map, "als": sparse, roofs and ground, few walls);
#   test: other seeds of those sites (4-5), and scenes the fit never saw: ground runs over the
#         real airborne tile, registered into the tile itself and into a photogrammetry-like map
#         of it, and negatives (sub-maps of one site registered into another's map).
# scripts/fit_confidence.py fits the model on `fit` and reports it on `test`.
# Raw results go to OUT/fit/<run> and OUT/test/<run> (default docs/results/calibration).
# ONLY=airborne: the runs whose map is airborne LiDAR alone (the survey's five seeds, the six tile
# runs), no negatives: docs/results/calibration-airborne, for scripts/airborne_features.py.
#
# usage: bash scripts/calibration_eval.sh [OUT]   (env: BUILD_DIR, RUNS_DIR, TRIALS,
#        ONLY=fit|test|airborne, FORCE=1 to re-evaluate runs whose results exist)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-docs/results/calibration}
BUILD_DIR=${BUILD_DIR:-build}
RUNS_DIR=${RUNS_DIR:-runs/calibration}
TRIALS=${TRIALS:-3}
ONLY=${ONLY:-}
TILE=${TILE:-../shared/data/aerial/autzen_trim.las}
TOOL="$BUILD_DIR/tools/mapalign"
[ -x "$TOOL" ] || { echo "build first: $TOOL missing" >&2; exit 2; }
mkdir -p "$OUT/fit" "$OUT/test" "$RUNS_DIR"

sim() {  # name args...
  local run="$RUNS_DIR/$1"
  shift
  [ -f "$run/manifest.json" ] || "$TOOL" simulate "$@" --scans 40 --out "$run" > /dev/null
}
# k = 1, 11, 21, 31, 40 scans under an unknown yaw, a tilt of up to 10 deg and 20 m shifts, the
# full map (the "complex" set-up) and the cropped one (basic), no prior, no gravity given; every
# distinct hypothesis is recorded (the probabilities are computed over all of them).
eval_run() {  # set name
  [ -f "$OUT/$1/$2/results.json" ] && [ -z "${FORCE:-}" ] && return 0
  "$TOOL" eval --run "$RUNS_DIR/$2/manifest.json" --presets default --max-scans 40 --k-step 10 \
    --trials "$TRIALS" --setups basic,complex --max-tilt 10 --max-hypotheses 64 \
    --out "$OUT/$1/$2" --quiet
}

# Negatives: sub-maps of one site (10, 20 and 40 scans) registered into another site's map;
# every answer is wrong. One JSON line per request (`mapalign register --json`).
negative() {  # set run map label
  local k sub
  for k in 10 20 40; do
    sub="$RUNS_DIR/neg-$4-$k.pcd"
    "$TOOL" submap --run "$RUNS_DIR/$2/manifest.json" --out "$sub" --scans "$k" --voxel-size 0.1 \
      > /dev/null
    "$TOOL" register --map "$RUNS_DIR/$3/map.pcd" --submap "$sub" --json --min-confidence 0 \
      --max-hypotheses 100 |
      python3 -c 'import json,sys; d=json.load(sys.stdin); d["label"]=sys.argv[1]; print(json.dumps(d))' \
        "$4-k$k" >> "$OUT/$1/negatives.jsonl"
  done
}

tile=(--scene tile --tile "$TILE" --tile-units feet --tile-scene 3d)  # ground runs over the tile
if [ "$ONLY" = airborne ]; then
  for s in 1 2 3 4 5; do
    part=fit && [ "$s" -ge 4 ] && part=test
    sim "als-$s" --scene outdoor --uav-map lidar --seed "$s" && eval_run "$part" "als-$s"
  done
  [ -f "$TILE" ] || { echo "tile missing: $TILE" >&2; exit 2; }
  for s in 1 2 3 4 5 6; do
    sim "lidar-$s" "${tile[@]}" --lidar hdl32 --seed "$s" && eval_run test "lidar-$s"
  done
  exit 0
fi
if [ "$ONLY" != test ]; then
  for s in 1 2 3; do
    sim "outdoor-$s" --scene outdoor --seed "$s" && eval_run fit "outdoor-$s"
    sim "indoor-$s" --scene indoor --seed "$s" && eval_run fit "indoor-$s"
    sim "als-$s" --scene outdoor --uav-map lidar --seed "$s" && eval_run fit "als-$s"
  done
  : > "$OUT/fit/negatives.jsonl"
  negative fit outdoor-1 indoor-1 outdoor-1-in-indoor-1
  negative fit indoor-1 outdoor-2 indoor-1-in-outdoor-2
  negative fit outdoor-2 outdoor-3 outdoor-2-in-outdoor-3
  negative fit indoor-2 indoor-3 indoor-2-in-indoor-3
  negative fit outdoor-3 indoor-2 outdoor-3-in-indoor-2
  negative fit indoor-3 outdoor-1 indoor-3-in-outdoor-1
  negative fit als-1 als-2 als-1-in-als-2
  negative fit outdoor-2 als-3 outdoor-2-in-als-3
fi
if [ "$ONLY" != fit ]; then
  for s in 4 5; do
    sim "outdoor-$s" --scene outdoor --seed "$s" && eval_run test "outdoor-$s"
    sim "indoor-$s" --scene indoor --seed "$s" && eval_run test "indoor-$s"
    sim "als-$s" --scene outdoor --uav-map lidar --seed "$s" && eval_run test "als-$s"
  done
  [ -f "$TILE" ] || { echo "tile missing: $TILE" >&2; exit 2; }
  for s in 1 2 3 4 5 6; do
    sim "lidar-$s" "${tile[@]}" --lidar hdl32 --seed "$s" && eval_run test "lidar-$s"
  done
  for s in 1 2; do
    sim "photo-$s" "${tile[@]}" --lidar os64 --uav-map photogrammetry --seed "$s" &&
      eval_run test "photo-$s"
  done
  : > "$OUT/test/negatives.jsonl"
  for s in 1 2 3 4 5 6; do negative test "lidar-$s" outdoor-4 "lidar-$s-in-outdoor-4"; done
  negative test outdoor-4 lidar-1 outdoor-4-in-lidar-1
  negative test indoor-4 outdoor-5 indoor-4-in-outdoor-5
  negative test outdoor-5 indoor-4 outdoor-5-in-indoor-4
  negative test photo-1 indoor-5 photo-1-in-indoor-5
  negative test indoor-5 photo-2 indoor-5-in-photo-2
  negative test als-4 als-5 als-4-in-als-5
  negative test lidar-1 als-4 lidar-1-in-als-4
fi
