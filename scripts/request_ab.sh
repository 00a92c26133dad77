#!/bin/bash
# Per-request time of two or more builds on the same tile sub-maps, with the map cached: each
# build indexes the tile once (`mapalign index`), then registers every sub-map with
# `mapalign register --map-index` (the Align call alone is timed, as the server's), with the
# default and with `--grid only`. Builds take turns within each round, so that drift of the
# machine shows as a difference between rounds rather than between builds.
# One JSON line per registration goes to OUT/requests.jsonl; scripts/request_ab_table.py renders
# it (medians per build and the answers compared).
#
# The sub-maps: the first K scans (voxel 0.1 m, as the evaluation's local maps) of each ground run
# of scripts/crossview_eval.sh over the tile (RUNS_DIR/lidar-N, made by that script).
#
# Then, as a second set, the synthesised sites of `mapalign demo --seed N` (DEMO_SEEDS; a ground
# sub-map of 15 m radius in a 60 m aerial-like map, where the descriptors' answer is confident
# and ICP goes to only a few grid candidates), the builds taking turns per site; one JSON line
# each to OUT/demo.jsonl.
#
# The sub-maps and indexes are kept in WORK (default runs/request-ab, not committed).
#
# usage: bash scripts/request_ab.sh OUT LABEL=BINARY LABEL=BINARY [...]
#        (env: RUNS_DIR, WORK, SEEDS, SCANS, ROUNDS, THREADS, DEMO_SEEDS; "" skips a set)
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 3 ] || { sed -n 2,21p "$0" >&2; exit 2; }
OUT=$1
shift
RUNS_DIR=${RUNS_DIR:-runs/crossview}
SEEDS=${SEEDS-"1 2 3 4 5 6"}
SCANS=${SCANS:-"11 21 40"}
ROUNDS=${ROUNDS:-3}
THREADS=${THREADS:-0}
WORK=${WORK:-runs/request-ab}
DEMO_SEEDS=${DEMO_SEEDS-"1 2 3 4 5 6 7 8"}
mkdir -p "$OUT" "$WORK"
labels=()
bins=()
for a in "$@"; do
  labels+=("${a%%=*}")
  bins+=("${a#*=}")
  [ -x "${a#*=}" ] || { echo "not a binary: ${a#*=}" >&2; exit 2; }
done
MAP="$RUNS_DIR/lidar-1/map.pcd"  # every tile run has the same map: the tile
[ -z "$SEEDS" ] || [ -f "$MAP" ] ||
  { echo "no tile runs in $RUNS_DIR: run scripts/crossview_eval.sh first" >&2; exit 2; }

# One JSON line of a registration's answer (ANSWER: `register --json` or `demo --json`; TRUTH:
# a file with T_map_submap, or "" for the demo's own ground_truth), the rest its labels.
record() {  # answer truth build round run k grid version
  python3 - "$@" <<'EOF'
import hashlib, json, sys
answer, truth, label, rnd, run, k, mode, version = sys.argv[1:]
a = json.load(open(answer))
best = a["hypotheses"][0] if a["hypotheses"] else None
print(json.dumps({
    "build": label, "version": version.strip(), "round": int(rnd), "run": run, "k": int(k),
    "grid": mode, "timings_ms": a["timings_ms"],
    # every field of every hypothesis, hashed: equal answers have equal hashes
    "answer_sha1": hashlib.sha1(json.dumps(a["hypotheses"], sort_keys=True).encode()).hexdigest(),
    "hypotheses": len(a["hypotheses"]),
    "best": None if best is None else {"T_map_submap": best["T_map_submap"],
                                       "confidence": best["confidence"]},
    "truth": json.load(open(truth))["T_map_submap"] if truth else a["ground_truth"]}))
EOF
}

for s in $SEEDS; do
  for k in $SCANS; do
    f="$WORK/lidar-$s-$k"
    [ -f "$f.pcd" ] || "${bins[0]}" submap --run "$RUNS_DIR/lidar-$s/manifest.json" --scans "$k" \
      --voxel-size 0.1 --out "$f.pcd" --truth-out "$f.truth.json" > /dev/null
  done
done
for i in "${!labels[@]}"; do
  [ -z "$SEEDS" ] || "${bins[$i]}" index --map "$MAP" --out "$WORK/${labels[$i]}.idx" \
    --threads "$THREADS" --quiet > /dev/null
done

: > "$OUT/requests.jsonl"
for round in $(seq 1 "$ROUNDS"); do
  for s in $SEEDS; do
    for k in $SCANS; do
      f="$WORK/lidar-$s-$k"
      for mode in auto only; do
        for i in "${!labels[@]}"; do
          "${bins[$i]}" register --map-index "$WORK/${labels[$i]}.idx" --submap "$f.pcd" \
            --grid "$mode" --min-confidence 0 --threads "$THREADS" --json > "$WORK/answer.json"
          record "$WORK/answer.json" "$f.truth.json" "${labels[$i]}" "$round" "lidar-$s" "$k" \
            "$mode" "$("${bins[$i]}" --version)" >> "$OUT/requests.jsonl"
        done
      done
    done
  done
done
echo "$(wc -l < "$OUT/requests.jsonl") registrations -> $OUT/requests.jsonl"

: > "$OUT/demo.jsonl"
for s in $DEMO_SEEDS; do
  for i in "${!labels[@]}"; do
    "${bins[$i]}" demo --seed "$s" --json > "$WORK/answer.json"
    record "$WORK/answer.json" "" "${labels[$i]}" 1 "demo-$s" 0 demo \
      "$("${bins[$i]}" --version)" >> "$OUT/demo.jsonl"
  done
done
rm -f "$WORK/answer.json"
echo "$(wc -l < "$OUT/demo.jsonl") demo registrations -> $OUT/demo.jsonl"
