#!/bin/bash
# Localize sessions replayed offline (core/eval/sessions.h): runs with odometry
# drift, one growing sub-map aligned every 4 scans under one unknown pose per session, each answer
# judged alone and as the session's accumulated belief for three tracker settings. Three sets,
# kept apart: `fit` (the simulated sites, seeds 1-3, their maps from cameras and, "als", the
# outdoor site's from an airborne LiDAR survey) chooses the setting, `test` (seeds 4-5, and ground
# runs over the real airborne tile) reports it, `holdout` (further survey seeds and tile
# trajectories, made after the choice) checks it on runs no choice has seen. Every alignment's hypotheses are recorded, so that
# other tracker rules can be replayed offline (scripts/session_pooling.py).
# scripts/sessions_table.py renders the results.
# Raw results go to OUT/<set>/<run>/sessions.json (default docs/results/sessions; sets fit, test,
# holdout).
#
# usage: bash scripts/sessions_eval.sh [OUT]   (env: BUILD_DIR, RUNS_DIR, SESSIONS, ONLY=fit|test (test: with holdout),
#        FORCE=1 to re-run runs whose results exist)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-docs/results/sessions}
BUILD_DIR=${BUILD_DIR:-build}
RUNS_DIR=${RUNS_DIR:-runs/sessions}
SESSIONS=${SESSIONS:-3}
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
# Odometry drift: 2 % of the distance driven in x and y, 0.1 deg of yaw per metre (random walks).
DRIFT=(--drift 0.02,0.1)
sessions() {  # set name
  [ -f "$OUT/$1/$2/sessions.json" ] && [ -z "${FORCE:-}" ] && return 0
  "$TOOL" eval --run "$RUNS_DIR/$2/manifest.json" --presets default --sessions "$SESSIONS" \
    --k-step 4 --max-scans 40 --max-tilt 10 --out "$OUT/$1/$2" --quiet
}

if [ "$ONLY" != test ]; then
  for s in 1 2 3; do
    sim "outdoor-$s" --scene outdoor --seed "$s" "${DRIFT[@]}" && sessions fit "outdoor-$s"
    sim "indoor-$s" --scene indoor --seed "$s" "${DRIFT[@]}" && sessions fit "indoor-$s"
    sim "als-$s" --scene outdoor --uav-map lidar --seed "$s" "${DRIFT[@]}" && sessions fit "als-$s"
  done
fi
if [ "$ONLY" != fit ]; then
  for s in 4 5; do
    sim "outdoor-$s" --scene outdoor --seed "$s" "${DRIFT[@]}" && sessions test "outdoor-$s"
    sim "indoor-$s" --scene indoor --seed "$s" "${DRIFT[@]}" && sessions test "indoor-$s"
    sim "als-$s" --scene outdoor --uav-map lidar --seed "$s" "${DRIFT[@]}" && sessions test "als-$s"
  done
  [ -f "$TILE" ] || { echo "tile missing: $TILE" >&2; exit 2; }
  for s in 1 2 3; do
    sim "lidar-$s" --scene tile --tile "$TILE" --tile-units feet --tile-scene 3d --lidar hdl32 \
      --seed "$s" "${DRIFT[@]}" && sessions test "lidar-$s"
  done
  # holdout/: seeds 6-7 of the survey and the tile's trajectories 4-6, added after the tracker's
  # stability rule had been chosen on fit/ (and looked at on test/; docs/evaluation.md,
  # "Localize sessions"): runs no choice has seen.
  mkdir -p "$OUT/holdout"
  for s in 6 7; do
    sim "als-$s" --scene outdoor --uav-map lidar --seed "$s" "${DRIFT[@]}" &&
      sessions holdout "als-$s"
  done
  for s in 4 5 6; do
    sim "lidar-$s" --scene tile --tile "$TILE" --tile-units feet --tile-scene 3d --lidar hdl32 \
      --seed "$s" "${DRIFT[@]}" && sessions holdout "lidar-$s"
  done
fi
