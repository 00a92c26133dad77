#!/bin/bash
# Cross-view diagnostics (docs/evaluation.md): for sub-maps of the tile runs made by
# scripts/crossview_eval.sh, how the grid score and the 3-D pre-score rank the right pose, and how
# the grids agree at it (bench/crossview_probe.cc). Writes OUT/<run>-k<K>.txt.
#
# usage: bash scripts/crossview_probe.sh [OUT]   (env: RUNS_DIR, BUILD_DIR, PROBES="run:k ...")
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-docs/eval/crossview-probe}
BUILD_DIR=${BUILD_DIR:-build}
RUNS_DIR=${RUNS_DIR:-runs/crossview}
PROBES=${PROBES:-"lidar-1:11 lidar-1:21 lidar-1:40 lidar-3:21 lidar-4:31 lidar-5:31"}
TOOL="$BUILD_DIR/tools/mapalign"
PROBE="$BUILD_DIR/bench/mapalign_crossview_probe"
[ -x "$PROBE" ] || { echo "build first (MAPALIGN_BUILD_BENCHMARKS=ON): $PROBE missing" >&2; exit 2; }
mkdir -p "$OUT"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for p in $PROBES; do
  run=${p%%:*}
  k=${p##*:}
  [ -f "$RUNS_DIR/$run/manifest.json" ] || { echo "missing run $RUNS_DIR/$run (crossview_eval.sh makes it)" >&2; exit 2; }
  # All tile runs share the tile as their map: one index.
  [ -f "$tmp/$run.idx" ] || "$TOOL" index --map "$RUNS_DIR/$run/map.pcd" --out "$tmp/$run.idx" > /dev/null
  "$TOOL" submap --run "$RUNS_DIR/$run/manifest.json" --scans "$k" --out "$tmp/sub.pcd" \
    --truth-out "$tmp/truth.json" > /dev/null
  "$PROBE" "$tmp/$run.idx" "$tmp/sub.pcd" "$tmp/truth.json" > "$OUT/$run-k$k.txt"
  echo "$run k=$k -> $OUT/$run-k$k.txt"
done
