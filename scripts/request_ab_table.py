#!/usr/bin/python3
"""Renders scripts/request_ab.sh's requests.jsonl and demo.jsonl: per set (the tile with
`--grid auto`, with `--grid only`, the demo's synthesised sites) and build, the median time per
request (the Align call, map cached) over every sub-map and round, its stages, the ratio to the
first build, how many best hypotheses are right (3 m / 5 deg; the translation error at the
sub-map frame's origin), and how many registrations every build answers identically (every field
of every hypothesis).

With --bench, the Google Benchmark outputs given (mapalign_pipeline_bench --benchmark_out, any
order; each names its build's commit) instead: per benchmark and commit, the mean real time over
the repetitions of every file, its per-stage counters, and the ratio to the first commit.

usage: python3 scripts/request_ab_table.py OUT/requests.jsonl [OUT/demo.jsonl ...]
       python3 scripts/request_ab_table.py --bench BENCH.json [...]
"""
import json
import math
import statistics
import sys

STAGES = ["preprocessing", "descriptors", "matching", "estimation", "refinement"]


def errors(best, truth):
    """Translation [m] and rotation [deg] error of a best hypothesis against the truth."""
    a, b = best["T_map_submap"], truth
    dt = math.sqrt(sum((a[4 * r + 3] - b[4 * r + 3]) ** 2 for r in range(3)))
    # trace(Ra^T Rb)
    tr = sum(a[4 * r + c] * b[4 * r + c] for r in range(3) for c in range(3))
    return dt, math.degrees(math.acos(max(-1.0, min(1.0, (tr - 1.0) / 2.0))))


SETS = {"auto": "tile, --grid auto", "only": "tile, --grid only", "demo": "demo sites"}


def main(paths):
    rows = [json.loads(line) for path in paths for line in open(path) if line.strip()]
    builds = list(dict.fromkeys(r["build"] for r in rows))
    modes = list(dict.fromkeys(r["grid"] for r in rows))
    print("| set | build | registrations | right | median total [ms] | "
          + " | ".join(f"{s} [ms]" for s in STAGES) + f" | total / {builds[0]} | identical |")
    print("|" + "---|" * (7 + len(STAGES)))
    for mode in modes:
        first = None
        for b in builds:
            sel = [r for r in rows if r["grid"] == mode and r["build"] == b]
            right = sum(1 for r in sel if r["best"] is not None and
                        (lambda e: e[0] <= 3.0 and e[1] <= 5.0)(errors(r["best"], r["truth"])))
            total = statistics.median(r["timings_ms"]["total"] for r in sel)
            first = total if first is None else first
            stages = [statistics.median(r["timings_ms"].get(s, 0.0) for r in sel) for s in STAGES]
            print(f"| {SETS.get(mode, mode)} | {b} | {len(sel)} | {right} | {total:.0f} | "
                  + " | ".join(f"{x:.0f}" for x in stages)
                  + f" | {total / first:.2f} | {identical(rows, mode)} |")
    return 0


def bench(paths):
    """The --bench table."""
    means = {}  # (benchmark, commit) -> [mean real time, refinement counter] per file
    for path in paths:
        j = json.load(open(path))
        commit = j["context"]["mapalign_commit"]
        for b in j["benchmarks"]:
            if b.get("aggregate_name") == "mean":
                name = b["run_name"].split("/min_time")[0]
                means.setdefault((name, commit), []).append(
                    (b["real_time"], b.get("refinement_ms", 0.0), b.get("label", "")))
    commits = list(dict.fromkeys(c for _, c in means))
    print(f"| benchmark | preset | commit | files | mean [ms] | refinement [ms] | "
          f"mean / {commits[0]} |")
    print("|---|---|---|---|---|---|---|")
    for name in dict.fromkeys(n for n, _ in means):
        first = None
        for c in commits:
            v = means.get((name, c))
            if not v:
                continue
            t = statistics.mean(x[0] for x in v)
            first = t if first is None else first
            print(f"| {name} | {v[0][2]} | {c} | {len(v)} | {t:.0f} | "
                  f"{statistics.mean(x[1] for x in v):.0f} | {t / first:.2f} |")
    return 0


def identical(rows, mode):
    """'same of all': the registrations of `mode` (sub-map, k, round) that every build answers
    with the same hash."""
    by_key = {}
    for r in rows:
        if r["grid"] == mode:
            by_key.setdefault((r["run"], r["k"], r["round"]), set()).add(r["answer_sha1"])
    return f"{sum(1 for v in by_key.values() if len(v) == 1)}/{len(by_key)}"


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    if sys.argv[1] == "--bench":
        sys.exit(bench(sys.argv[2:]))
    sys.exit(main(sys.argv[1:]))
