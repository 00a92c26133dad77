#!/usr/bin/python3
"""Successes of `default` on the cross-view tile runs (k >= MIN_K scans) for the baseline and for
each ablation under docs/eval/crossview-ablation/ (raw results.csv per run, see its README.md).

usage: python3 scripts/crossview_ablation.py [BASELINE_DIR] [ABLATION_DIR] [--min-k K]
"""
import csv
import glob
import os
import sys


def successes(root, min_k):
    """(successes, trials, per-run successes) of `default` over root/lidar-*/results.csv."""
    total = ok = 0
    per_run = {}
    for path in sorted(glob.glob(os.path.join(root, "lidar-*", "results.csv"))):
        run = os.path.basename(os.path.dirname(path))
        with open(path, newline="") as f:
            rows = [r for r in csv.DictReader(f)
                    if r["preset"] == "default" and int(r["k"]) >= min_k]
        per_run[run] = f"{sum(int(r['success']) for r in rows)}/{len(rows)}"
        total += len(rows)
        ok += sum(int(r["success"]) for r in rows)
    return ok, total, per_run


def main(argv):
    min_k = 11
    if "--min-k" in argv:
        i = argv.index("--min-k")
        min_k = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    base = argv[1] if len(argv) > 1 else "docs/eval/crossview"
    abl = argv[2] if len(argv) > 2 else "docs/eval/crossview-ablation"
    print(f"| variant | success, k >= {min_k} | per run |")
    print("|---|---|---|")
    for name, root in [("baseline (" + base + ")", base)] + [
            (d, os.path.join(abl, d)) for d in sorted(os.listdir(abl))
            if os.path.isdir(os.path.join(abl, d))]:
        ok, total, per_run = successes(root, min_k)
        print(f"| {name} | {ok}/{total} | " + ", ".join(f"{k} {v}" for k, v in per_run.items())
              + " |")


if __name__ == "__main__":
    main(sys.argv)
