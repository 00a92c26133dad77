#!/usr/bin/python3
"""Localize sessions replayed (scripts/sessions_eval.sh): scans until the robot is first shown a
right answer at >= 0.5, and wrong answers shown at >= 0.5, for each alignment alone and for the
session's accumulated belief under each tracker setting (new_data_exponent).

usage: python3 scripts/sessions_table.py DIR   (DIR/fit/<run>/sessions.json, DIR/test/<run>/...,
       DIR/holdout/<run>/... when there)
Prints Markdown: one table per set and map kind, then the setting the fit set chooses: the one with the fewest
scans in all (a session never right counts as its last k plus one step) among those that showed no
wrong answer at >= 0.5, the most conservative (largest exponent) on a tie.
"""
import glob
import json
import os
import statistics
import sys

ACCEPT = 0.5


def load(set_dir):
    runs = []
    for path in sorted(glob.glob(os.path.join(set_dir, "*", "sessions.json"))):
        with open(path) as f:
            runs.append((os.path.basename(os.path.dirname(path)), json.load(f)))
    return runs


def load_sets(root):
    """The fit, test and holdout sets under root (a set that is not there: empty)."""
    return tuple(load(os.path.join(root, s)) for s in ("fit", "test", "holdout"))


def by_kind(set_name, runs):
    """(title, runs) for each map kind (a run name's prefix) of one set, in name order."""
    for g in sorted({r.split("-")[0] for r, _ in runs}):
        yield f"{set_name}: {g}", [(r, d) for r, d in runs if r.split("-")[0] == g]


def modes(runs):
    exps = runs[0][1]["new_data_exponents"]
    return [("alignment alone", None)] + [(f"session belief, exponent {e:g}", i)
                                         for i, e in enumerate(exps)]


def shown(step, mode):
    return step["single"] if mode is None else step["tracked"][mode]


def stats(runs, mode):
    """(sessions, reached, scans to first right >= ACCEPT per session, wrong shown >= ACCEPT)."""
    firsts, wrong, sessions = [], 0, 0
    for _, d in runs:
        step_k = d["params"]["k_step"]
        for s in d["sessions"]:
            sessions += 1
            first = None
            for st in s["steps"]:
                a = shown(st, mode)
                if a["probability"] >= ACCEPT and not a["right"]:
                    wrong += 1
                if first is None and a["probability"] >= ACCEPT and a["right"]:
                    first = st["k"]
            firsts.append(first if first is not None else s["steps"][-1]["k"] + step_k)
            if first is None:
                firsts[-1] = -firsts[-1]  # never: marked negative
    return sessions, firsts, wrong


def cost(firsts):
    return sum(abs(f) for f in firsts)


def table(title, runs):
    print(f"**{title}** ({', '.join(r for r, _ in runs)})")
    print()
    print("| answer shown to the robot | sessions | right at >= 0.5 reached | median scans to it "
          "(reached) | scans in all (never: last k + step) | wrong shown at >= 0.5 |")
    print("|---|---|---|---|---|---|")
    for name, mode in modes(runs):
        n, firsts, wrong = stats(runs, mode)
        reached = [f for f in firsts if f > 0]
        med = f"{statistics.median(reached):g}" if reached else "-"
        print(f"| {name} | {n} | {len(reached)} | {med} | {cost(firsts)} | {wrong} |")
    print()


def main(argv):
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    root = argv[0]
    fit, test, holdout = load_sets(root)
    if not fit:
        print(f"no sessions under {root}/fit", file=sys.stderr)
        return 2
    table("fit: the simulated sites, seeds 1-3", fit)
    for set_name, runs in (("test", test), ("holdout", holdout)):
        for title, group in by_kind(set_name, runs):
            table(title, group)
    exps = fit[0][1]["new_data_exponents"]
    base = cost(stats(fit, None)[1])
    best = None
    for i, e in sorted(enumerate(exps), key=lambda x: -x[1]):
        _, firsts, wrong = stats(fit, i)
        if wrong == 0 and (best is None or cost(firsts) < best[2]):
            best = (i, e, cost(firsts))
    if best is None:
        print("No setting showed no wrong answer at >= 0.5 on the fit set.")
    else:
        print(f"Chosen on the fit set: exponent {best[1]:g} ({best[2]} scans in all against "
              f"{base} for each alignment alone, {100.0 * (1 - best[2] / base):.0f} % fewer).")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
