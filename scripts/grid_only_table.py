#!/usr/bin/python3
"""The grid alone against the default on the same cross-view sub-maps (docs/eval/crossview-grid,
made by `CONFIGS=default,default+grid PRESETS=0 PEER=0 bash scripts/crossview_eval.sh
docs/eval/crossview-grid`): per map kind, how many registrations give the same best hypothesis
(translation within 1 mm, the same success) and the same probability (within 1e-6) with
`default+grid` (`--grid only`: the descriptor stages skipped) as with `default`, and the median
time per request of each (the same sub-maps, the same run, two trials at a time).

usage: python3 scripts/grid_only_table.py [DIR]
"""
import glob
import json
import os
import statistics
import sys

KINDS = [("lidar", "airborne LiDAR (the tile)"), ("photo", "photogrammetry-like"),
         ("synthetic", "synthetic site"), ("als", "synthetic, airborne LiDAR")]


def trials(path):
    with open(path) as f:
        out = {}
        for t in json.load(f)["trials"]:
            out.setdefault(t["preset"], {})[(t["k"], t["trial"], t["setup"])] = t
        return out


def main(root):
    rows = []
    for kind, label in KINDS:
        n = same_best = same_p = 0
        t_default, t_grid = [], []
        runs = sorted(glob.glob(os.path.join(root, kind + "-*", "results.json")))
        for path in runs:
            by = trials(path)
            d, g = by.get("default", {}), by.get("default+grid", {})
            for key, a in d.items():
                b = g.get(key)
                if b is None:
                    continue
                n += 1
                ea, eb = a.get("e_t"), b.get("e_t")
                if a["success"] == b["success"] and (
                        (ea is None and eb is None) or
                        (ea is not None and eb is not None and abs(ea - eb) <= 1e-3)):
                    same_best += 1
                if abs(a["confidence"] - b["confidence"]) <= 1e-6:
                    same_p += 1
                t_default.append(a["timings_ms"]["total"])
                t_grid.append(b["timings_ms"]["total"])
        if not n:
            continue
        md, mg = statistics.median(t_default), statistics.median(t_grid)
        rows.append([label, str(len(runs)), str(n), f"{same_best}/{n}", f"{same_p}/{n}",
                     f"{md:.0f}", f"{mg:.0f}", f"{mg / md:.2f}"])
    head = ["map kind", "runs", "registrations", "same best hypothesis", "same probability",
            "default [ms]", "grid only [ms]", "grid only / default"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "docs/eval/crossview-grid"))
