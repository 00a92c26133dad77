#!/usr/bin/python3
"""The free-space evidence by run: Hypothesis::above_top (the share of the sub-map above the map's
top surface) of the right and the wrong hypotheses of `mapalign eval` runs (their results.json,
every recorded hypothesis with its truth), as a Markdown table: count, median and range of each.

usage: python3 scripts/above_top_table.py DIR   (DIR/<run>/results.json)
"""
import glob
import json
import os
import statistics
import sys


def cell(values):
    if not values:
        return "0 | - | -"
    return (f"{len(values)} | {statistics.median(values):.3f} | "
            f"{min(values):.3f}-{max(values):.3f}")


def main(argv):
    if len(argv) != 1 or argv[0].startswith("-"):
        print(__doc__, file=sys.stderr)
        return 2
    paths = sorted(glob.glob(os.path.join(argv[0], "*", "results.json")))
    if not paths:
        print(f"no results.json under {argv[0]}", file=sys.stderr)
        return 2
    print("| run | right | median | range | wrong | median | range |")
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        with open(path) as f:
            trials = json.load(f)["trials"]
        right, wrong = [], []
        for t in trials:
            for h in t.get("hypotheses", []):
                (right if h["success"] else wrong).append(h["above_top"])
        print(f"| {os.path.basename(os.path.dirname(path))} | {cell(right)} | {cell(wrong)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
