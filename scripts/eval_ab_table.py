#!/usr/bin/python3
"""Two cross-view evaluations of the same sub-maps (scripts/crossview_eval.sh, the same seeds)
compared per map kind and configuration: successes, the median errors of the best hypotheses
that succeed, right and wrong best answers at confidence >= 0.5, the highest confidence of a
wrong best answer, and the trials whose best hypothesis changed between right and wrong. For a
change that is meant to save time without changing what is found (the answers may move by
centimetres, so compare_answers.py's field-by-field check cannot be the test).

usage: python3 scripts/eval_ab_table.py BEFORE_DIR AFTER_DIR
"""
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from crossview_table import CONFIDENT, KINDS, SHORT, read_rows  # noqa: E402


def key(r):
    """A trial's identity in both evaluations."""
    return (r["run"], r["preset"], r["k"], r["trial"])


def summary(rows):
    """The figures of one side for one kind and configuration."""
    ok = [r for r in rows if int(r["success"])]
    wrong = [r for r in rows if int(r["answered"]) and not int(r["success"])]
    med = (lambda f: statistics.median(float(r[f]) for r in ok) if ok else float("nan"))
    return {
        "success": f"{len(ok)}/{len(rows)}",
        "e_t": f"{med('e_t'):.2f}",
        "e_r": f"{med('e_r_deg'):.2f}",
        "right_conf": str(sum(1 for r in ok if float(r["confidence"]) >= CONFIDENT)),
        "wrong_conf": str(sum(1 for r in wrong if float(r["confidence"]) >= CONFIDENT)),
        "max_wrong": f"{max((float(r['confidence']) for r in wrong), default=0.0):.3f}",
    }


def main(before_dir, after_dir):
    before = {key(r): r for r in read_rows(before_dir)}
    after = {key(r): r for r in read_rows(after_dir)}
    common = sorted(set(before) & set(after))
    print(f"{len(common)} trials in both ({len(before)} before, {len(after)} after).\n")
    cols = ["success", "e_t", "e_r", "right_conf", "wrong_conf", "max_wrong"]
    print("| map | configuration | successes | median e_t of successes [m] | median e_r [deg] "
          "| right at conf >= 0.5 | wrong at conf >= 0.5 | highest wrong confidence "
          "| right -> wrong | wrong -> right |")
    print("|---" * 10 + "|")
    for kind, _ in KINDS:
        trials = [k for k in common if k[0].startswith(kind + "-")]
        for config in dict.fromkeys(k[1] for k in trials):
            ks = [k for k in trials if k[1] == config]
            b = summary([before[k] for k in ks])
            a = summary([after[k] for k in ks])
            cells = [b[c] if a[c] == b[c] else f"{b[c]} -> {a[c]}" for c in cols]
            lost = sum(1 for k in ks if int(before[k]["success"]) and not int(after[k]["success"]))
            won = sum(1 for k in ks if not int(before[k]["success"]) and int(after[k]["success"]))
            print(f"| {SHORT[kind]} | {config} | " + " | ".join(cells) + f" | {lost} | {won} |")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
