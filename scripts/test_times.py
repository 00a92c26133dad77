#!/usr/bin/env python3
"""Prints the slowest tests of one ctest run and checks the run against its time budget.

Usage: test_times.py JUNIT.xml --suite NAME --budget SECONDS [--top N]

JUNIT.xml is what `ctest --output-junit` wrote. The budget is on the summed test time of the run
(the CPU-side cost of the suite, independent of -j); a run over budget prints a line that starts
with "BUDGET EXCEEDED", so that a suite that grows slow is seen in the CI log the day it happens.
It is a warning: a slower machine must not fail CI on time alone. TEST_BUDGET_STRICT=1 makes it
exit 3.
"""
import argparse
import os
import sys
import xml.etree.ElementTree as ET


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("junit")
    ap.add_argument("--suite", required=True)
    ap.add_argument("--budget", type=float, required=True, help="summed test seconds allowed")
    ap.add_argument("--top", type=int, default=10)
    args = ap.parse_args()
    try:
        root = ET.parse(args.junit).getroot()
    except (OSError, ET.ParseError) as e:
        print(f"test_times: cannot read {args.junit}: {e}", file=sys.stderr)
        return 2
    cases = []
    for tc in root.iter("testcase"):
        status = tc.get("status", "run")
        if tc.find("failure") is not None:
            status = "failed"
        elif tc.find("skipped") is not None:
            status = "skipped"
        cases.append((float(tc.get("time", "0") or 0), tc.get("name", "?"), status))
    total = sum(t for t, _, _ in cases)
    cases.sort(reverse=True)
    print(f"== {args.suite}: {len(cases)} tests, {total:.0f} s summed test time "
          f"(budget {args.budget:.0f} s); the {min(args.top, len(cases))} slowest:")
    for t, name, status in cases[: args.top]:
        mark = "" if status in ("run", "passed") else f"  [{status}]"
        print(f"  {t:8.1f} s  {name}{mark}")
    if total > args.budget:
        print(f"BUDGET EXCEEDED: {args.suite} took {total:.0f} s of test time, budget "
              f"{args.budget:.0f} s")
        return 3 if os.environ.get("TEST_BUDGET_STRICT", "0") == "1" else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
