#!/usr/bin/env python3
"""A before/after table of Google Benchmark runs: the mean real time [ms] of each benchmark in each
run, in the order given (interleave the runs, before / after / before / after, so that drift of the
machine shows as a difference between the two befores).

    python3 scripts/ab_bench_table.py LABEL=RUN.json [LABEL=RUN.json ...]

RUN.json: `--benchmark_out=RUN.json --benchmark_out_format=json --benchmark_repetitions=N`.
"""
import json
import sys


def means(path):
    """Benchmark name (without the min_time / real_time suffixes) -> mean real time [ms]."""
    with open(path) as f:
        data = json.load(f)
    out = {}
    for b in data["benchmarks"]:
        if b.get("aggregate_name") != "mean":
            continue
        name = b["run_name"].split("/min_time")[0]
        scale = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[b["time_unit"]]
        out[name] = b["real_time"] * scale
    return out


def main(argv):
    if len(argv) < 2 or any("=" not in a for a in argv[1:]):
        print(__doc__, file=sys.stderr)
        return 2
    runs = [(a.split("=", 1)[0], means(a.split("=", 1)[1])) for a in argv[1:]]
    names = list(runs[0][1])
    print("| benchmark | " + " | ".join(label for label, _ in runs) + " |")
    print("|---|" + "---|" * len(runs))
    for n in names:
        cells = [f"{m[n]:.0f} ms" if n in m else "-" for _, m in runs]
        print(f"| {n} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
