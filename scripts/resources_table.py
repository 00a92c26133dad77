#!/usr/bin/python3
"""docs/deployment.md's peak memory of mapalign-server, from scripts/resources_bench.sh results.

Each file (docs/results/resources/*.json) is one run of the script: a cold and a warm start of the
server holding one map, its VmHWM and VmRSS read from /proc once health is SERVING.

usage: python3 scripts/resources_table.py FILE...
"""
import json
import sys

PHASES = {"cold": "cold start: read the map, build its index, write the cache",
          "warm": "warm start: read the index from the cache"}


def main(paths):
    """Prints one line naming each run, then the table (a row per run and phase)."""
    runs = []
    for p in paths:
        with open(p) as f:
            runs.append(json.load(f))
    for r in runs:
        m = r["machine"]
        dirty = " (uncommitted changes)" if r["tree_dirty"] else ""
        print(f"Run of {r['commit']}{dirty} on {r['date'][:10]}: {m['nproc']} cores ({m['cpu']}), "
              f"{m['mem_gib']} GiB, load average {m['loadavg_1min']:g}; map of "
              f"{r['map_points']:,} points; `{r['command']}`.")
    print("\n| phase | to SERVING | VmHWM (peak RSS) | VmRSS when SERVING |\n|---|---|---|---|")
    for r in runs:
        for ph in r["phases"]:
            hwm = ph["vmhwm_kb"]
            print(f"| {PHASES.get(ph['phase'], ph['phase'])} | {ph['ready_seconds']:.1f} s | "
                  f"{hwm:,} kB ({hwm / 1024:.0f} MiB) | {ph['vmrss_kb']:,} kB |")


if __name__ == "__main__":
    main(sys.argv[1:])
