#!/usr/bin/python3
"""The default working voxel before (a fixed 0.25 m) and after (chosen from the map), per pair.

Reads scripts/voxel_defaults.sh's raw results (docs/results/voxel/defaults.json): one
`mapalign register` per pair and mode, the best hypothesis against the truth.

usage: python3 scripts/voxel_table.py FILE
"""
import json
import sys


def cell(r):
    """One registration: the verdict, the errors and the probability of the best hypothesis."""
    if not r["hypotheses"]:
        return "no hypothesis"
    verdict = "right" if r["success"] else "wrong"
    return (f"{verdict}: {r['e_t_m']:.2f} m, {r['e_r_deg']:.2f} deg, p {r['probability']:.2f}")


def main(path):
    """Prints the run's line, then a row per pair."""
    with open(path) as f:
        d = json.load(f)
    m = d["meta"]
    dirty = " (uncommitted source changes)" if m["tree_dirty"] else ""
    print(f"Run of {m['commit']}{dirty} on {m['date'][:10]}: {m['nproc']} cores, load average "
          f"{m['loadavg_1min']:.2f}; `{m['command']}`.")
    by = {}
    order = []
    for r in d["rows"]:
        if r["pair"] not in by:
            order.append(r["pair"])
        by.setdefault(r["pair"], {})[r["mode"]] = r
    print("\n| pair | success bound | voxel before | best hypothesis before | time before | "
          "voxel after | best hypothesis after | time after |\n|---|---|---|---|---|---|---|---|")
    right = {"before": 0, "after": 0}
    for p in order:
        b, a = by[p]["before"], by[p]["after"]
        right["before"] += bool(b["success"])
        right["after"] += bool(a["success"])
        print(f"| {p} | {b['max_t_m']:g} m / {b['max_r_deg']:g} deg | {b['voxel_m']:.3f} m | "
              f"{cell(b)} | {b['total_ms']:.0f} ms | {a['voxel_m']:.3f} m | {cell(a)} | "
              f"{a['total_ms']:.0f} ms |")
    print(f"\nRight: {right['before']} of {len(order)} before, {right['after']} of {len(order)} "
          "after.")


if __name__ == "__main__":
    main(sys.argv[1])
