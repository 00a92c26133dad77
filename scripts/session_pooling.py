#!/usr/bin/python3
"""Tracker rules replayed offline on the Localize sessions of scripts/sessions_eval.sh, whose
records list every hypothesis of every alignment (T_map_odom, probability, right or not).

The deployed rule (HypothesisTracker, core/pipeline/hypothesis_tracker.cc) multiplies each
track's belief by the alignment's probability for it, "none" by the alignment's "none", tempered
by the weight w = new_share ^ exponent. That takes an alignment's posterior for its likelihood,
so the prior is counted at every update: consistent answers at 0.01 never add up. The rule
replayed beside it counts the prior once: with N placements a priori equally likely (1 / N
each), an alignment's likelihood of a listed placement is N times its probability, of an unlisted
one its "none" probability, so a track gains w (log N + log p) an update, "none" w log p_none,
and a new track starts at its 1 / N share of "none". log N = 0 is the deployed Bayes rule; the
deployed tracker also shows a placement that stays put at STABLE_P or more (its stable_* rule,
scripts/session_stability.py), which this replay applies to the deployed rule's rows. The script
checks that its replay of the deployed tracker gives the recorded beliefs (to 1e-9) and exits 1
when it does not.

usage: python3 scripts/session_pooling.py DIR   (DIR/fit/<run>/sessions.json, DIR/test/...,
       DIR/holdout/... when there)
Prints Markdown: per set, the robot's answers alone, under the deployed rule, and under the
rule that counts the prior once for each log N and exponent of POOLING.
"""
import math
import sys

import numpy as np

import sessions_table as st

FLOOR = 1e-6  # kFloor of hypothesis_tracker.cc
MATCH_T, MATCH_R = 3.0, math.radians(5.0)  # HypothesisTrackerParams' match gate
MAX_TRACKS = 16
# HypothesisTrackerParams' stability rule (scripts/session_stability.py derives it).
STABLE_N, STABLE_T, STABLE_R = 4, 1.01, math.radians(2.39)
DEPLOYED_EXPONENT = 0.5  # HypothesisTrackerParams::new_data_exponent
STABLE_MARGIN, STABLE_P = 2.0, 0.97
POOLING = [(4.0, 1.0), (8.0, 1.0), (12.0, 1.0), (4.0, 0.5), (8.0, 0.5), (12.0, 0.5)]


def move(a, b):
    """(translation [m], rotation [rad]) from pose a to pose b."""
    d = np.linalg.inv(a) @ b
    c = min(1.0, max(-1.0, (np.trace(d[:3, :3]) - 1.0) / 2.0))
    return np.linalg.norm(a[:3, 3] - b[:3, 3]), math.acos(c)


def near_within(a, b, max_t, max_r):
    """IsNearDuplicate (core/pipeline/hypotheses.cc) at max_t [m] and max_r [rad]."""
    t, r = move(a, b)
    return t < max_t and r < max_r


def near(a, b):
    """IsNearDuplicate at the tracker's match gate."""
    return near_within(a, b, MATCH_T, MATCH_R)


def match(hyps, tracks):
    """MatchTracks: each hypothesis, most probable first, continues the nearest free track."""
    out, taken = [-1] * len(hyps), set()
    for i in sorted(range(len(hyps)), key=lambda i: -hyps[i][1]):
        best = math.inf
        for j, t in enumerate(tracks):
            if j in taken or not near(hyps[i][0], t["T"]):
                continue
            d = np.linalg.norm(hyps[i][0][:3, 3] - t["T"][:3, 3])
            if d < best:
                best, out[i] = d, j
        if out[i] >= 0:
            taken.add(out[i])
    return out


def normalise(tracks, log_none):
    """NormaliseBelief in logs: most probable first, the weakest beyond MAX_TRACKS to none."""
    tracks.sort(key=lambda t: -t["log"])
    for t in tracks[MAX_TRACKS:]:
        log_none = np.logaddexp(log_none, t["log"])
    del tracks[MAX_TRACKS:]
    total = log_none
    for t in tracks:
        total = np.logaddexp(total, t["log"])
    for t in tracks:
        t["log"] -= total
    return log_none - total


def stable_track(recent, tracks):
    """HypothesisTracker::UpdateStability: the index of the track that the last STABLE_N
    alignments' best answers, each leading its second by STABLE_MARGIN, stay put on (-1: none).
    `recent`: (leads, T) of each alignment so far."""
    if STABLE_N <= 0 or len(recent) < STABLE_N:
        return -1
    window = recent[-STABLE_N:]
    latest = window[-1][1]
    if not all(ok and near_within(T, latest, STABLE_T, STABLE_R) for ok, T in window):
        return -1
    for j, t in enumerate(tracks):
        if np.array_equal(t["T"], latest):
            return j
    return -1


def leads(hyps, margin=STABLE_MARGIN):
    """(leads, best): this alignment's best hypothesis (T, p, right; None without one) and
    whether it is at least `margin` times as probable as its second (the first of equal bests is
    the best, as in the C++)."""
    if not hyps:
        return False, None
    b = max(range(len(hyps)), key=lambda i: (hyps[i][1], -i))
    second = max([p for i, (_, p, _) in enumerate(hyps) if i != b], default=0.0)
    return hyps[b][1] > 0 and hyps[b][1] >= margin * second, hyps[b]


def replay(steps, log_n, exponent, stable=False):
    """The answer shown after each step: (probability, right) of the most probable track; with
    `stable`, the deployed tracker's raise of a placement that stays put."""
    tracks, log_none, shown, recent = [], 0.0, [], []
    for i, s in enumerate(steps):
        hyps = [(np.array(h["T_map_odom"], dtype=float).reshape(4, 4), h["probability"],
                 h["right"]) for h in s["listed"]]
        w = 1.0 if i == 0 else min(1.0, max(FLOOR, s["new_share"])) ** exponent
        listed = sum(min(1.0, max(0.0, p)) for _, p, _ in hyps)
        l_none = w * math.log(max(FLOOR, 1.0 - listed))
        m = match(hyps, tracks)
        gain = [l_none] * len(tracks)
        for (T, p, right), j in zip(hyps, m):
            if j >= 0:
                gain[j] = w * (log_n + math.log(max(FLOOR, p)))
                tracks[j]["T"], tracks[j]["right"] = T, right
        for t, g in zip(tracks, gain):
            t["log"] += g
        for (T, p, right), j in zip(hyps, m):
            if j < 0:  # one of the placements "none" stood for
                tracks.append({"T": T, "right": right,
                               "log": log_none - log_n + w * (log_n + math.log(max(FLOOR, p)))})
        log_none = normalise(tracks, log_none + l_none)
        ok, best = leads(hyps)
        recent.append((ok, best[0] if best else None))
        j = stable_track(recent, tracks) if stable else -1
        if j >= 0 and math.exp(tracks[j]["log"]) < STABLE_P:
            shown.append((STABLE_P, tracks[j]["right"]))  # the others scaled under 1 - STABLE_P
        else:
            shown.append((math.exp(tracks[0]["log"]), tracks[0]["right"]) if tracks
                         else (0.0, False))
    return shown


def check_deployed(runs):
    """The replay at log N = 0 against the recorded beliefs of every exponent; the largest gap."""
    worst = 0.0
    for _, d in runs:
        for e_i, e in enumerate(d["new_data_exponents"]):
            for s in d["sessions"]:
                for (p, right), step in zip(replay(s["steps"], 0.0, e, stable=True),
                                            s["steps"]):
                    rec = step["tracked"][e_i]
                    worst = max(worst, abs(p - rec["probability"]))
                    if right != rec["right"]:
                        worst = math.inf
    return worst


def outcome(runs, answers):
    """(sessions, reached, scans in all, wrong shown at >= ACCEPT) of answers(session)."""
    n = reached = scans = wrong = 0
    for _, d in runs:
        step_k = d["params"]["k_step"]
        for s in d["sessions"]:
            n += 1
            first = None
            for (p, right), step in zip(answers(s), s["steps"]):
                wrong += p >= st.ACCEPT and not right
                if first is None and p >= st.ACCEPT and right:
                    first = step["k"]
            reached += first is not None
            scans += first if first is not None else s["steps"][-1]["k"] + step_k
    return n, reached, scans, wrong


def table(title, runs):
    print(f"**{title}** ({', '.join(r for r, _ in runs)})")
    print()
    print("| answer shown to the robot | sessions | right at >= 0.5 reached | scans in all "
          "(never: last k + step) | wrong shown at >= 0.5 |")
    print("|---|---|---|---|---|")
    rows = [("alignment alone",
             lambda s: [(x["single"]["probability"], x["single"]["right"]) for x in s["steps"]]),
            (f"deployed rule, exponent {DEPLOYED_EXPONENT:g}",
             lambda s: replay(s["steps"], 0.0, DEPLOYED_EXPONENT, stable=True))]
    for log_n, e in POOLING:
        rows.append((f"prior counted once, log N {log_n:g}, exponent {e:g}",
                     lambda s, log_n=log_n, e=e: replay(s["steps"], log_n, e)))
    results = []
    for name, answers in rows:
        n, reached, scans, wrong = outcome(runs, answers)
        results.append((name, scans, wrong))
        print(f"| {name} | {n} | {reached} | {scans} | {wrong} |")
    print()
    if len(runs) > 1:  # the same by run: right reached / wrong shown at >= ACCEPT
        print("By run (sessions with a right answer at >= 0.5 / wrong answers shown at >= 0.5):")
        print()
        print("| answer shown to the robot | " + " | ".join(r for r, _ in runs) + " |")
        print("|---|" + "---|" * len(runs))
        for name, answers in rows:
            cells = []
            for r in runs:
                _, reached, _, wrong = outcome([r], answers)
                cells.append(f"{reached} / {wrong}")
            print(f"| {name} | " + " | ".join(cells) + " |")
        print()
        print("Each alignment alone, by run: steps whose best answer is right, and the "
              "probabilities of the best answers, right and wrong:")
        print()
        print("| run | steps | best answer right | right: probability, min-max | "
              "wrong: probability, min-max |")
        print("|---|---|---|---|---|")

        def span(v):
            return f"{min(v):.2f}-{max(v):.2f}" if v else "-"
        for r, d in runs:
            steps = [x["single"] for s in d["sessions"] for x in s["steps"]]
            right = [x["probability"] for x in steps if x["right"]]
            wrong = [x["probability"] for x in steps if not x["right"] and x["probability"] > 0]
            print(f"| {r} | {len(steps)} | {len(right)} | {span(right)} | {span(wrong)} |")
        print()
    return results


def main(argv):
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    fit, test, holdout = st.load_sets(argv[0])
    runs = fit + test + holdout
    if not runs or any("listed" not in x for _, d in runs for s in d["sessions"]
                       for x in s["steps"]):
        print(f"no sessions with hypothesis lists under {argv[0]}", file=sys.stderr)
        return 2
    gap = check_deployed(runs)
    if gap > 1e-9:
        print(f"the replay of the deployed rule differs from the records by {gap}",
              file=sys.stderr)
        return 1
    fitted = table("fit: the simulated sites, seeds 1-3", fit)
    for set_name, set_runs in (("test", test), ("holdout", holdout)):
        for title, group in st.by_kind(set_name, set_runs):
            table(title, group)
    # As sessions_table.py chooses: the fewest scans in all among the rows with no wrong answer.
    base = fitted[0][1]
    name, scans, _ = min((r for r in fitted if r[2] == 0), key=lambda r: r[1])
    print(f"Chosen on the fit set: {name} ({scans} scans in all against {base} for each "
          f"alignment alone, {100.0 * (1 - scans / base):.0f} % fewer).")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
