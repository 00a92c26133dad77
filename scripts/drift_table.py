#!/usr/bin/python3
"""Tables of docs/evaluation.md, "Odometry drift and map scale error", from `mapalign eval` runs.

Each results.json is one outdoor run (the same seed and trials): the run without drift or scale
error, the drift run and the scale run; a row per configuration (PRESETS) and run.
usage: python3 scripts/drift_table.py --table II|trials RESULTS.json...
  II      Table II cells (first reliable k) for each set-up
  trials  success share per k on the full map (complex), successes and wrong answers over every
          trial of the three set-ups, median e_t and e_r of the successes (the range over set-ups)
"""
import argparse
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plot_eval import SETUPS, load, reliable_cell  # noqa: E402

PRESETS = ["default", "clique"]
# A run's label by its folder under docs/eval/.
LABELS = {"issue8-outdoor": "no error", "outdoor-drift": "drift 0.02, 0.1 deg/m",
          "outdoor-scale": "scale error 1 %"}


def share(x):
    """A success share as the table writes it: 0, 1 or .33."""
    return "0" if x == 0 else "1" if x == 1 else f"{x:.2f}".lstrip("0")


def span(values, unit):
    """The range of per-set-up medians: `0.10 m` or `0.11-0.13 m`."""
    lo, hi = f"{min(values):.2f}", f"{max(values):.2f}"
    return f"{lo} {unit}" if lo == hi else f"{lo}-{hi} {unit}"


def rows(runs, kind):
    """The table's lines for the runs [(label, results)]."""
    if kind == "II":
        lines = ["| configuration | " + " | ".join(SETUPS) + " |", "|---|" + "---|" * len(SETUPS)]
    else:
        lines = ["| configuration | complex, per k | successes | wrong "
                 "| median e_t, e_r of successes |", "|---|---|---|---|---|"]
    for preset in PRESETS:
        for label, r in runs:
            by = {s["setup"]: s for s in r["summaries"] if s["preset"] == preset}
            name = f"`{preset}`, {label}"
            if kind == "II":
                cells = [reliable_cell(by.get(su), r["ks"][-1]) for su in SETUPS]
                lines.append(f"| {name} | " + " | ".join(cells) + " |")
                continue
            trials = [t for t in r["trials"] if t["preset"] == preset]
            ok = [t for t in trials if t["success"]]
            wrong = sum(1 for t in trials if t["answered"] and not t["success"])
            per_k = " ".join(share(x) for x in by["complex"]["success_rate"])
            et = [statistics.median(t["e_t"] for t in ok if t["setup"] == su) for su in SETUPS]
            er = [statistics.median(t["e_r_deg"] for t in ok if t["setup"] == su) for su in SETUPS]
            lines.append(f"| {name} | {per_k} | {len(ok)} of {len(trials)} | {wrong} of "
                         f"{len(trials)} | {span(et, 'm')}, {span(er, 'deg')} |")
    return lines


def main():
    """Prints the table asked for."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--table", choices=["II", "trials"], required=True)
    ap.add_argument("results", nargs="+")
    a = ap.parse_args()
    runs = [(LABELS.get(os.path.basename(os.path.dirname(os.path.abspath(p))),
                        os.path.basename(os.path.dirname(os.path.abspath(p)))), load(p))
            for p in a.results]
    print("\n".join(rows(runs, a.table)))


if __name__ == "__main__":
    main()
