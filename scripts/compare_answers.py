#!/usr/bin/env python3
"""Whether two evaluation runs gave the same answers: every trial of each run's results.json
(`mapalign eval --out DIR/RUN`) compared field by field, timings, machine and version left out.

    python3 scripts/compare_answers.py BEFORE_DIR AFTER_DIR

BEFORE_DIR and AFTER_DIR hold one sub-directory per run (the same names in both). Prints one line
per run ("same" or "DIFFER", and the differing trials' fields); exits with the number of runs that
differ. A refactor that must not change behaviour is checked by running the same `mapalign eval`
commands (same seeds) with the build before and after it.
"""
import json
import os
import sys

SKIP = {"timings", "timings_ms", "wall_seconds", "machine", "version", "index_builds"}


def strip(x):
    if isinstance(x, dict):
        return {k: strip(v) for k, v in x.items()
                if not (k.startswith("t_") or "ms" in k.split("_") or k in SKIP)}
    if isinstance(x, list):
        return [strip(v) for v in x]
    return x


def main(a, b):
    bad = 0
    for run in sorted(os.listdir(a)):
        ta = strip(json.load(open(os.path.join(a, run, "results.json")))["trials"])
        tb = strip(json.load(open(os.path.join(b, run, "results.json")))["trials"])
        same = ta == tb
        print(run, len(ta), "same" if same else "DIFFER")
        if not same:
            bad += 1
            if len(ta) != len(tb):
                print("  trial counts differ:", len(ta), len(tb))
            for i, (x, y) in enumerate(zip(ta, tb)):
                if x != y:
                    keys = [k for k in x if x.get(k) != y.get(k)]
                    print("  trial", i, x.get("preset"), "k =", x.get("k"), keys[:8])
    return bad


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], sys.argv[2]))
