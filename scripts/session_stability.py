#!/usr/bin/python3
"""Whether a Localize session's answer that stays put is a right one, and the rule the tracker
takes from it (HypothesisTrackerParams' stable_*), replayed offline on the sessions of
scripts/sessions_eval.sh (every hypothesis of every alignment recorded).

A robot's sub-map grows with every update, so successive alignments share most of their data and
are not independent; but a wrong placement that fits one sub-map often stops fitting when it
grows, and the best answer moves. The rule shows the best answer as sure (in the tables: at
>= 0.5) when the alignment itself gives it 0.5 or more, or when the best answers of the last n
alignments lie within a gate of the latest one, each at least MARGIN times as probable as its
alignment's second (two equal placements are not settled by repetition).

The gate and n come from the fit set alone: the gate is the 95th percentile of a right best
answer's move (translation, rotation) from one alignment to the next; n the fewest alignments
that show no wrong answer there. The probability shown, the one-sided 95 % lower bound of the
share of right answers among those the rule makes sure on the fit set, rounded down to 0.01.
The script checks that the tracker's constants (session_pooling.py's STABLE_*, the C++
defaults) are these, and exits 1 when they are not.

usage: python3 scripts/session_stability.py DIR   (DIR/fit/<run>/sessions.json, DIR/test/...,
       DIR/holdout/... when there)
Prints Markdown: the derived rule; per set, for the alignment alone and for n = 2..MAX_N at the
tracker's match gate (3 m / 5 deg) and at the derived one, the sessions that reach a right answer
shown as sure, the scans that takes in all (a session that never does counts its last k plus one
step) and the wrong answers shown as sure; then, by run, the longest run of one wrong placement
as the best answer.
"""
import math
import sys

import numpy as np

import session_pooling as sp
import sessions_table as st

MAX_N = 6
MARGIN = 2.0  # the best at least twice as probable as the second
TRACKER_GATE = (sp.MATCH_T, sp.MATCH_R)


def bests(session):
    """Each step's best listed hypothesis: (T_map_odom, probability, right, leads), or None;
    `leads`: at least MARGIN times its second (session_pooling.leads)."""
    out = []
    for step in session["steps"]:
        hyps = [(np.array(h["T_map_odom"], dtype=float).reshape(4, 4), h["probability"],
                 h["right"]) for h in step["listed"]]
        ok, best = sp.leads(hyps, MARGIN)
        out.append(best + (ok,) if best else None)
    return out


def stable(best, i, n, gate):
    """Whether the best answers of steps i-n+1..i lie within `gate` of step i's, each leading."""
    if i + 1 < n or best[i] is None:
        return False
    return all(best[j] is not None and best[j][3] and
               sp.near_within(best[j][0], best[i][0], *gate) for j in range(i - n + 1, i + 1))


def shown(session, n, gate):
    """(sure, right, by the rule) after each step (n = 0: the alignment's own >= ACCEPT alone)."""
    best = bests(session)
    out = []
    for i, b in enumerate(best):
        if b is None:
            out.append((False, False, False))
            continue
        by_rule = n > 0 and stable(best, i, n, gate)
        out.append((b[1] >= st.ACCEPT or by_rule, b[2], by_rule))
    return out


def outcome(runs, n, gate):
    """(sessions, reached, scans in all, wrong shown as sure) under rule n at `gate`."""
    count = reached = scans = wrong = 0
    for _, d in runs:
        step_k = d["params"]["k_step"]
        for s in d["sessions"]:
            count += 1
            first = None
            for (sure, right, _), step in zip(shown(s, n, gate), s["steps"]):
                wrong += sure and not right
                if first is None and sure and right:
                    first = step["k"]
            reached += first is not None
            scans += first if first is not None else s["steps"][-1]["k"] + step_k
    return count, reached, scans, wrong


def derive(fit):
    """The gate, n and shown probability from the fit set (the module's docstring)."""
    moves = []
    for _, d in fit:
        for s in d["sessions"]:
            b = bests(s)
            moves += [sp.move(b[i - 1][0], b[i][0]) for i in range(1, len(b))
                      if b[i] is not None and b[i - 1] is not None and b[i][2] and b[i - 1][2]]
    moves = np.array(moves)
    gate = (round(float(np.percentile(moves[:, 0], 95)), 2),
            math.radians(round(math.degrees(float(np.percentile(moves[:, 1], 95))), 2)))
    n = min(k for k in range(2, MAX_N + 1) if outcome(fit, k, gate)[3] == 0)
    made_sure = [(right) for _, d in fit for s in d["sessions"]
                 for _, right, by_rule in shown(s, n, gate) if by_rule]
    k, total = sum(made_sure), len(made_sure)
    # One-sided 95 % lower bound (Clopper-Pearson; k = total: 0.05^(1/total)).
    lower = 0.05 ** (1.0 / total) if k == total else float("nan")
    return gate, n, math.floor(lower * 100) / 100, k, total, len(moves)


def table(title, runs, gate_derived):
    print(f"**{title}** ({', '.join(r for r, _ in runs)})")
    print()
    print("| answer shown as sure | sessions | right reached | scans in all | wrong shown |")
    print("|---|---|---|---|---|")
    rows = [("alignment at >= 0.5 alone", 0, TRACKER_GATE)]
    for label, gate in (("the tracker's 3 m / 5 deg", TRACKER_GATE),
                        (f"{gate_derived[0]:g} m / {math.degrees(gate_derived[1]):g} deg",
                         gate_derived)):
        rows += [(f"or the same leading answer {n} alignments running, within {label}", n, gate)
                 for n in range(2, MAX_N + 1)]
    for name, n, gate in rows:
        count, reached, scans, wrong = outcome(runs, n, gate)
        print(f"| {name} | {count} | {reached} | {scans} | {wrong} |")
    print()


def longest_wrong(d):
    """The most consecutive steps with one wrong placement as the best answer, over sessions."""
    longest = 0
    for s in d["sessions"]:
        best = bests(s)
        run = 0
        for i, b in enumerate(best):
            if b is None or b[2]:
                run = 0
            elif run > 0 and not best[i - 1][2] and sp.near(best[i - 1][0], b[0]):
                run += 1
            else:
                run = 1
            longest = max(longest, run)
    return longest


def main(argv):
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    fit, test, holdout = st.load_sets(argv[0])
    if not fit or not test or any("listed" not in x for _, d in fit + test + holdout
                                  for s in d["sessions"] for x in s["steps"]):
        print(f"no sessions with hypothesis lists under {argv[0]}", file=sys.stderr)
        return 2
    gate, n, p, k, total, moves = derive(fit)
    print(f"Derived on the fit set: the gate {gate[0]:g} m / {math.degrees(gate[1]):g} deg (the "
          f"95th percentile of {moves} moves of a right best answer between alignments), "
          f"{n} alignments running, probability {p:.2f} ({k} of {total} answers the rule made "
          f"sure there were right).")
    print()
    deployed = (sp.STABLE_N, sp.STABLE_T, sp.STABLE_R, sp.STABLE_MARGIN, sp.STABLE_P)
    if deployed != (n, gate[0], gate[1], MARGIN, p) and \
            not np.allclose(deployed, (n, gate[0], gate[1], MARGIN, p), rtol=0, atol=1e-9):
        print(f"the tracker's rule {deployed} is not the derived one", file=sys.stderr)
        return 1
    table("fit: the simulated sites, seeds 1-3", fit, gate)
    for set_name, set_runs in (("test", test), ("holdout", holdout)):
        for title, group in st.by_kind(set_name, set_runs):
            table(title, group, gate)
    print("The longest run of one wrong placement as the best answer, in consecutive "
          "alignments (within 3 m / 5 deg of each other), by run:")
    print()
    runs = fit + test + holdout
    print("| " + " | ".join(r for r, _ in runs) + " |")
    print("|" + "---|" * len(runs))
    print("| " + " | ".join(str(longest_wrong(d)) for _, d in runs) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
