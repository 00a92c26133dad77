#!/usr/bin/python3
"""The vertical share of each map (scripts/vertical_share.sh's records): how it was made, its
share of normals within 30 deg of horizontal, and whether the default treats it as seen from above
(CrossViewParams::top_down_vertical_share), by kind, lowest share first.

usage: python3 scripts/vertical_share_table.py [FILE]
"""
import json
import sys


def main(path):
    with open(path) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    rows.sort(key=lambda r: r["vertical_share"])
    print("| map | how it was made | points | working voxel [m] | vertical share | seen from above |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['map']} | {r['kind']} | {r['points']} | {r['voxel']:.3f} | "
              f"{r['vertical_share']:.3f} | {'yes' if r['top_down'] else 'no'} |")
    above = [r["vertical_share"] for r in rows if r["kind"].startswith("seen from above")]
    ground = [r["vertical_share"] for r in rows if r["kind"].startswith("made on the ground")]
    if above and ground:
        print()
        print(f"Seen from above: {min(above):.3f}-{max(above):.3f}; made on the ground: "
              f"{min(ground):.3f}-{max(ground):.3f}.")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs/results/top-down/vertical-share.jsonl")
