#!/usr/bin/python3
"""Ranking study of the cross-view candidates (docs/evaluation.md): how often each rule for
ranking the refined candidates of one sub-map puts a right one (3 m / 5 deg) first.

The candidates come from `mapalign eval --all-candidates` (every grid candidate refined in full,
every distinct hypothesis returned with its scores); `extract` turns those results.json files into
one CSV, the default mode prints the table from that CSV. Sub-maps of fewer than 11 scans are left
out, as in docs/eval/crossview/tables.md.

usage: python3 scripts/crossview_ranking.py extract EVAL_DIR... > candidates.csv
       python3 scripts/crossview_ranking.py [--by-kind] [candidates.csv]
       (default docs/eval/crossview-ranking/candidates.csv; --by-kind: one column for the tile's
       runs, one for the others, as in docs/evaluation.md)
"""
import csv
import json
import os
import sys

FIELDS = ["grid_score", "plane_fitness", "fitness", "agreement", "structure", "confidence"]
MIN_K = 11
# The product's rule (core/pipeline/hypotheses.cc): q first (0 for all on the tile), then the
# tangent-plane share plus a quarter of fitness, after every candidate under 0.6 x the best grid
# score.
GATE = 0.6


def extract(dirs):
    w = csv.writer(sys.stdout, lineterminator="\n")
    w.writerow(["run", "k", "trial", "candidate"] + FIELDS + ["from_grid", "e_t", "e_r_deg",
                                                             "success"])
    for d in dirs:
        run = os.path.basename(os.path.normpath(d))
        with open(os.path.join(d, "results.json")) as f:
            r = json.load(f)
        for o in r["trials"]:
            for i, h in enumerate(o["hypotheses"]):
                w.writerow([run, o["k"], o["trial"], i] + [f"{h[x]:.4f}" for x in FIELDS] +
                           [int(h["from_grid"]), h["e_t"], h["e_r_deg"], int(h["success"])])


def table(path, by_kind):
    subs = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if int(row["k"]) < MIN_K:
                continue
            h = {x: float(row[x]) for x in FIELDS}
            h["success"] = row["success"] == "1"
            subs.setdefault((row["run"], row["k"], row["trial"]), []).append(h)
    if by_kind:
        subs = {(("tile (6 runs)" if run.startswith("lidar-") else
                  "photogrammetry + synthetic (3 runs)"), k, run + "/" + t): hs
                for (run, k, t), hs in subs.items()}
    runs = sorted({key[0] for key in subs}, key=lambda r: (not r.startswith("tile"), r))

    def gated(hs, h):
        return h["grid_score"] < GATE * max(x["grid_score"] for x in hs)

    rules = [
        ("fitness + tangent-plane share (previous tie)",
         lambda hs, h: h["fitness"] + h["plane_fitness"]),
        ("tangent-plane share", lambda hs, h: h["plane_fitness"]),
        ("grid score", lambda hs, h: h["grid_score"]),
        ("agreement", lambda hs, h: h["agreement"]),
        ("grid score x tangent-plane share", lambda hs, h: h["grid_score"] * h["plane_fitness"]),
        ("grid score + tangent-plane share", lambda hs, h: h["grid_score"] + h["plane_fitness"]),
        ("share + 0.25 fitness, grid gate 0.6 (the build before the probability model)",
         lambda hs, h: h["plane_fitness"] + 0.25 * h["fitness"] - (2 if gated(hs, h) else 0)),
    ]
    print("| rule | " + " | ".join(runs) + " | all |")
    print("|---|" + "---|" * (len(runs) + 1))
    recall = {r: 0 for r in runs}
    count = {r: 0 for r in runs}
    for (run, _, _), hs in subs.items():
        count[run] += 1
        recall[run] += any(h["success"] for h in hs)
    for name, f in rules:
        ok = {r: 0 for r in runs}
        for (run, _, _), hs in subs.items():
            ok[run] += max(hs, key=lambda h: f(hs, h))["success"]
        print(f"| {name} | " + " | ".join(f"{ok[r]}/{count[r]}" for r in runs) +
              f" | {sum(ok.values())}/{sum(count.values())} |")
    print("| a right candidate among them (recall) | " +
          " | ".join(f"{recall[r]}/{count[r]}" for r in runs) +
          f" | {sum(recall.values())}/{sum(count.values())} |")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "extract":
        extract(sys.argv[2:])
    else:
        args = [a for a in sys.argv[1:] if a != "--by-kind"]
        table(args[0] if args else "docs/eval/crossview-ranking/candidates.csv",
              "--by-kind" in sys.argv)
