#!/bin/bash
# The airborne runs of the calibration (scripts/calibration_eval.sh: the simulated airborne survey,
# seeds 1-3 to fit and 4-5 to test, and the six ground runs over the real tile), evaluated again by
# the current build, whose records carry each hypothesis's position spread (position_sd_max,
# position_sd_min). scripts/airborne_features.py fits the confidence model on them with and
# without features made from it. Same commands and runs as calibration_eval.sh.
#
# usage: bash scripts/airborne_features.sh [OUT]   (env: BUILD_DIR, RUNS_DIR, TRIALS, TILE)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-docs/results/calibration-airborne}
BUILD_DIR=${BUILD_DIR:-build}
RUNS_DIR=${RUNS_DIR:-runs/calibration}
TRIALS=${TRIALS:-3}
TILE=${TILE:-../shared/data/aerial/autzen_trim.las}
TOOL="$BUILD_DIR/tools/mapalign"
[ -x "$TOOL" ] || { echo "build first: $TOOL missing" >&2; exit 2; }
[ -f "$TILE" ] || { echo "tile missing: $TILE" >&2; exit 2; }
mkdir -p "$OUT/fit" "$OUT/test" "$RUNS_DIR"

sim() {  # name args...
  local run="$RUNS_DIR/$1"
  shift
  [ -f "$run/manifest.json" ] || "$TOOL" simulate "$@" --scans 40 --out "$run" > /dev/null
}
eval_run() {  # set name
  local out="$OUT/$1/$2"
  "$TOOL" eval --run "$RUNS_DIR/$2/manifest.json" --presets default --max-scans 40 --k-step 10 \
    --trials "$TRIALS" --setups basic,complex --max-tilt 10 --max-hypotheses 64 \
    --out "$out" --quiet > /dev/null
  rm -f "$out/results.csv" "$out/reliability.csv"  # the fit reads results.json only
}

for s in 1 2 3; do sim "als-$s" --scene outdoor --uav-map lidar --seed "$s" && eval_run fit "als-$s"; done
for s in 4 5; do sim "als-$s" --scene outdoor --uav-map lidar --seed "$s" && eval_run test "als-$s"; done
tile=(--scene tile --tile "$TILE" --tile-units feet --tile-scene 3d)
for s in 1 2 3 4 5 6; do
  sim "lidar-$s" "${tile[@]}" --lidar hdl32 --seed "$s" && eval_run test "lidar-$s"
done
python3 scripts/airborne_features.py "$OUT" docs/results/calibration
