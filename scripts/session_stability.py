#!/usr/bin/python3
"""Whether a Localize session's answer that stays put is a right one: replayed offline on the
sessions of scripts/sessions_eval.sh (every hypothesis of every alignment recorded).

A robot's sub-map grows with every update, so successive alignments share most of their data and
are not independent; but a wrong placement that fits one sub-map often stops fitting when it
grows, and the best answer moves. The rule replayed here shows the best answer as sure (in the
tables: at >= 0.5) when the alignment itself gives it 0.5 or more, or when the best answers of
the last n alignments are one placement (each within the tracker's 3 m / 5 deg gate of the
latest, in T_map_odom). It is an analysis: nothing in the product uses it.

usage: python3 scripts/session_stability.py DIR   (DIR/fit/<run>/sessions.json, DIR/test/...)
Prints Markdown: per set, for the alignment alone and for n = 2..MAX_N, the sessions that reach
a right answer shown as sure, the scans that takes in all (a session that never does counts its
last k plus one step) and the wrong answers shown as sure; then, by test run, the longest run of
one wrong placement as the best answer.
"""
import os
import sys

import numpy as np

import session_pooling as sp
import sessions_table as st

MAX_N = 6


def bests(session):
    """Each step's best listed hypothesis: (T_map_odom, probability, right), or None."""
    out = []
    for step in session["steps"]:
        if not step["listed"]:
            out.append(None)
            continue
        h = max(step["listed"], key=lambda x: x["probability"])
        out.append((np.array(h["T_map_odom"], dtype=float).reshape(4, 4), h["probability"],
                    h["right"]))
    return out


def stable(best, i, n):
    """Whether the best answers of steps i-n+1..i are one placement (n <= 1: always)."""
    if n <= 1:
        return best[i] is not None
    if i + 1 < n or best[i] is None:
        return False
    return all(best[j] is not None and sp.near(best[j][0], best[i][0])
               for j in range(i - n + 1, i))


def shown(session, n):
    """(sure, right) after each step: the alignment's own best at >= ACCEPT, or n-stable."""
    best = bests(session)
    out = []
    for i, b in enumerate(best):
        if b is None:
            out.append((False, False))
            continue
        sure = b[1] >= st.ACCEPT or (n > 0 and stable(best, i, n))
        out.append((sure, b[2]))
    return out


def outcome(runs, n):
    """(sessions, reached, scans in all, wrong shown as sure) under rule n (0: alignment alone)."""
    count = reached = scans = wrong = 0
    for _, d in runs:
        step_k = d["params"]["k_step"]
        for s in d["sessions"]:
            count += 1
            first = None
            for (sure, right), step in zip(shown(s, n), s["steps"]):
                wrong += sure and not right
                if first is None and sure and right:
                    first = step["k"]
            reached += first is not None
            scans += first if first is not None else s["steps"][-1]["k"] + step_k
    return count, reached, scans, wrong


def longest_wrong(d):
    """The most consecutive steps with one wrong placement as the best answer, over sessions."""
    longest = 0
    for s in d["sessions"]:
        best = bests(s)
        run = 0
        for i, b in enumerate(best):
            if b is None or b[2]:
                run = 0
            elif run > 0 and best[i - 1] is not None and not best[i - 1][2] and \
                    sp.near(best[i - 1][0], b[0]):
                run += 1
            else:
                run = 1
            longest = max(longest, run)
    return longest


def table(title, runs):
    print(f"**{title}** ({', '.join(r for r, _ in runs)})")
    print()
    print("| answer shown as sure | sessions | right reached | scans in all | wrong shown |")
    print("|---|---|---|---|---|")
    rows = []
    for n in range(0, MAX_N + 1):
        if n == 1:
            continue
        name = "alignment at >= 0.5 alone" if n == 0 else \
            f"or the same best answer {n} alignments running"
        count, reached, scans, wrong = outcome(runs, n)
        rows.append((n, scans, wrong))
        print(f"| {name} | {count} | {reached} | {scans} | {wrong} |")
    print()
    return rows


def main(argv):
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    fit = st.load(os.path.join(argv[0], "fit"))
    test = st.load(os.path.join(argv[0], "test"))
    if not fit or not test or any("listed" not in x for _, d in fit + test
                                  for s in d["sessions"] for x in s["steps"]):
        print(f"no sessions with hypothesis lists under {argv[0]}", file=sys.stderr)
        return 2
    fitted = table("fit: the simulated sites, seeds 1-3", fit)
    for g in sorted({r.split("-")[0] for r, _ in test}):
        table(f"test: {g}", [(r, d) for r, d in test if r.split("-")[0] == g])
    print("The longest run of one wrong placement as the best answer, in consecutive "
          "alignments, by run:")
    print()
    runs = fit + test
    print("| " + " | ".join(r for r, _ in runs) + " |")
    print("|" + "---|" * len(runs))
    print("| " + " | ".join(str(longest_wrong(d)) for _, d in runs) + " |")
    print()
    base = fitted[0][1]
    safe = [r for r in fitted if r[2] == 0]
    n, scans, _ = min(safe, key=lambda r: r[1])
    rule = "the alignment alone" if n == 0 else f"n = {n}"
    print(f"Fewest scans on the fit set with no wrong answer shown: {rule} ({scans} scans in all "
          f"against {base}, {100.0 * (1 - scans / base):.0f} % fewer).")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
