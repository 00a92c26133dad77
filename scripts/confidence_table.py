#!/usr/bin/python3
"""Wrong answers by confidence in committed `mapalign eval` runs: for each run and threshold, how
many best answers reached it and how many of those were wrong (outside 3 m / 5 deg), and the
highest confidence of a wrong answer.

usage: python3 scripts/confidence_table.py [--thresholds 0.3,0.4] RESULTS.json...
"""
import json
import os
import sys


def main(argv):
    thresholds = [0.3, 0.4]
    paths = []
    i = 0
    while i < len(argv):
        if argv[i] == "--thresholds":
            thresholds = [float(x) for x in argv[i + 1].split(",")]
            i += 2
            continue
        paths.append(argv[i])
        i += 1
    head = "| run | answered | right |" + "".join(
        f" wrong of accepted at >= {t} |" for t in thresholds) + " worst wrong confidence |"
    print(head)
    print("|---" * (4 + len(thresholds)) + "|")
    for p in paths:
        with open(p) as f:
            trials = json.load(f)["trials"]
        answered = [t for t in trials if t.get("answered")]
        right = sum(1 for t in answered if t["success"])
        cells = []
        for th in thresholds:
            acc = [t for t in answered if t["confidence"] >= th]
            cells.append(f"{sum(1 for t in acc if not t['success'])} of {len(acc)}")
        worst = max((t["confidence"] for t in answered if not t["success"]), default=None)
        run = os.path.basename(os.path.dirname(p))
        print(f"| {run} | {len(answered)} | {right} | " + " | ".join(cells) +
              f" | {'-' if worst is None else f'{worst:.3f}'} |")


if __name__ == "__main__":
    main(sys.argv[1:])
