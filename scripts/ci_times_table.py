#!/usr/bin/python3
"""The README's table of CI times, from the raw lines of `CI=true bash .ci/run` runs.

Each file (docs/results/ci-times-*.txt) holds the lines kept from one run's output: test.sh's
phase lines ("test.sh: build done at 763 s"), ctest's totals, the budget reports of
scripts/test_times.py, and the run's exit code and wall time ("rc=0 elapsed=3069"); its line
"# label: ..." names the run in the table. The ASan build is the sanitizer phase less its suite's
wall time.

usage: python3 scripts/ci_times_table.py FILE...
"""
import re
import sys


def mmss(seconds):
    return f"{seconds // 60} min {seconds % 60} s"


def row(path):
    with open(path) as f:
        text = f.read()
    label = re.search(r"^# label: (.+)$", text, re.M)
    if not label:
        sys.exit(f"{path}: no '# label:' line")
    done = {m.group(1): int(m.group(2))
            for m in re.finditer(r"^test\.sh: (\w+) done at (\d+) s$", text, re.M)}
    walls = [float(x) for x in re.findall(r"^Total Test time \(real\) = +([\d.]+) sec$", text, re.M)]
    summed = {m.group(1): int(m.group(2)) for m in
              re.finditer(r"^== (Release|ASan \+ UBSan): \d+ tests, (\d+) s summed", text, re.M)}
    rc = re.search(r"^rc=(\d+) elapsed=(\d+)$", text, re.M)
    total = int(rc.group(2)) if rc else done["fuzzers"]
    asan_suite = round(walls[-1])  # the last ctest run (the container label runs before it)
    # The container demo's phase (runs before the sanitizers) is in newer runs only.
    after_tests = done.get("containers", done["tests"])
    containers = f"{after_tests - done['tests']} s" if "containers" in done else "-"
    return (f"| {label.group(1)} | {done['install']} s | {done['build'] - done['install']} s | "
            f"{done['tests'] - done['build']} s ({summed['Release']:,} s summed) | "
            f"{containers} | "
            f"{done['sanitizers'] - after_tests - asan_suite} s | "
            f"{asan_suite} s ({summed['ASan + UBSan']:,} s summed) | "
            f"{done['fuzzers'] - done['sanitizers']} s | {mmss(total)} |")


def main(paths):
    print("| run | install | Release build | normal suite | container demo | ASan build | ASan suite | fuzzers | total |")
    print("|---|---|---|---|---|---|---|---|---|")
    for p in paths:
        print(row(p))


if __name__ == "__main__":
    main(sys.argv[1:])
