#!/usr/bin/env python3
"""Whether two evaluation runs gave the same answers: every trial of each run's results.json
(`mapalign eval --out DIR/RUN`) compared field by field, timings, machine and version left out.

    python3 scripts/compare_answers.py BEFORE_DIR AFTER_DIR [--ignore FIELD,FIELD...]

BEFORE_DIR and AFTER_DIR hold one sub-directory per run (the same names in both; other entries
are skipped). Prints one line
per run ("same" or "DIFFER", and the differing trials' fields); exits with the number of runs that
differ. A refactor that must not change behaviour is checked by running the same `mapalign eval`
commands (same seeds) with the build before and after it. --ignore leaves out fields that only
the newer build records (a report field added between the two builds is not an answer).
"""
import json
import os
import sys

SKIP = {"timings", "timings_ms", "wall_seconds", "machine", "version", "index_builds"}


def strip(x, skip):
    if isinstance(x, dict):
        return {k: strip(v, skip) for k, v in x.items()
                if not (k.startswith("t_") or "ms" in k.split("_") or k in skip)}
    if isinstance(x, list):
        return [strip(v, skip) for v in x]
    return x


def main(a, b, ignore=()):
    bad = 0
    skip = SKIP | set(ignore)
    for run in sorted(os.listdir(a)):
        if not os.path.isfile(os.path.join(a, run, "results.json")):
            continue  # not a run (a table, the negatives' CSV)
        ta = strip(json.load(open(os.path.join(a, run, "results.json")))["trials"], skip)
        tb = strip(json.load(open(os.path.join(b, run, "results.json")))["trials"], skip)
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
    args = sys.argv[1:]
    ignore = []
    if len(args) == 4 and args[2] == "--ignore":
        ignore = [f for f in args[3].split(",") if f]
        args = args[:2]
    if len(args) != 2:
        sys.exit(__doc__)
    sys.exit(main(args[0], args[1], ignore))
