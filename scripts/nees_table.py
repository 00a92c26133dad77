#!/usr/bin/python3
"""Consistency of the hypotheses' covariance (docs/evaluation.md): the NEES e^T cov^-1 e of each
right best answer (3 m / 5 deg) of `mapalign eval` runs. A consistent 6-DoF covariance gives a
NEES that follows chi-square with 6 degrees of freedom: median 5.35, 95 % of them under 12.59.

usage: python3 scripts/nees_table.py EVAL_DIR...   (each with a results.json)
"""
import json
import os
import statistics
import sys

CHI2_6_95 = 12.592


def main(dirs):
    print("| run | right answers with a covariance | median NEES | within the 95 % bound | "
          "median e_t [m] |")
    print("|---|---|---|---|---|")
    for d in dirs:
        with open(os.path.join(d, "results.json")) as f:
            r = json.load(f)
        nees = []
        et = []
        for o in r["trials"]:
            if not o["hypotheses"] or not o["hypotheses"][0]["success"]:
                continue
            h = o["hypotheses"][0]
            if h.get("nees") is None:
                continue
            nees.append(h["nees"])
            et.append(h["e_t"])
        name = os.path.basename(os.path.normpath(d))
        if not nees:
            print(f"| {name} | 0 | - | - | - |")
            continue
        within = sum(n <= CHI2_6_95 for n in nees)
        print(f"| {name} | {len(nees)} | {statistics.median(nees):.3g} | "
              f"{within}/{len(nees)} | {statistics.median(et):.3f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
