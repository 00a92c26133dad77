#!/usr/bin/python3
"""The confidence model of RankHypotheses (core/pipeline/hypotheses.h), fitted and tested.

Each request's distinct hypotheses compete with "none of these": hypothesis i gets the logit
s_i = w . x_i (features below) and the probability p_i = exp(s_i) / (1 + sum_j exp(s_j)), so the
probabilities of one answer add up to at most 1 and the rest is "none". w is the maximum
likelihood fit (Newton, a small L2 penalty) over the requests of the fit set, where a request's
label is the set of its hypotheses within 3 m / 5 deg of the truth (none when empty), in two
stages:
  1. every weight but the free-space one on the sites whose map is camera-made (simulated
     photogrammetry: walls seen, evidence strong) and their negatives;
  2. with those fixed, the free-space weight and the bias on the whole fit set, the airborne LiDAR
     sites ("als": roofs and ground, few walls) included, where a right placement's evidence is
     weak and what tells it from a wrong one is the free space it leaves empty.
Fitting all weights on everything at once lets the weak airborne evidence drag down the camera
sites' calibration (measured: far fewer right answers at 0.5 or more indoors).
The deployed model is that fit with "none" made more likely by a margin delta (every logit lowered
by delta): the smallest multiple of 0.1 that keeps every wrong hypothesis of the fit set under
SAFE_BELOW. It trades a little calibration for no confident wrong answer on the fit set; both are
reported.

Input: the raw results of scripts/calibration_eval.sh: DIR/fit and DIR/test, each with
`<run>/results.json` (`mapalign eval`, the hypotheses of every trial with their truth) and
`negatives.jsonl` (`mapalign register --json` of sub-maps into another site's map: all wrong).

usage: python3 scripts/fit_confidence.py DIR [--model-out FILE] [--png FILE] [--cpp] [--single-stage]
  prints the fit and test figures as Markdown tables (docs/evaluation.md, Calibration);
  --model-out writes the weights and figures as JSON; --png the reliability diagram;
  --cpp prints the weights as the C++ initialiser of HypothesisParams::confidence_weights;
  --single-stage fits every weight on the whole fit set at once (the comparison; not deployed).
"""
import glob
import json
import math
import os
import sys

import numpy as np

# The features of one hypothesis; the C++ twin is ConfidenceFeatures in core/pipeline/hypotheses.cc
# (same order). rmse_share is rmse over the overlap distance the request was scored with
# (AlignDiagnostics::overlap_distance, twice the working voxel); above_top_excess is above_top
# less the request's least (AlignDiagnostics::least_above_top; the recorded hypotheses' least
# when a record has none).
FEATURES = ["bias", "fitness", "agreement", "structure", "plane_fitness", "rmse_share",
            "above_top_excess"]
STAGE2 = (0, 6)  # the weights fitted in stage 2 (indices into FEATURES)
STAGE2_GROUPS = ("als",)  # run groups (and negatives naming them) left out of stage 1
L2 = 0.01  # on every weight but the bias
SAFE_BELOW = 0.45  # the deployed model's bound on the fit set's wrong hypotheses
# The model before the free-space feature (fitted on the camera-map sites alone), for comparison
# on the same records: its free-space weight is 0.
PREVIOUS_WEIGHTS = [-21.5066, 9.1111, 17.3708, 11.6643, 6.8486, -19.0912, 0.0]
BINS = 10
THRESHOLDS = (0.3, 0.5)


def features(h, overlap_distance, least_above_top):
    return [1.0, h["fitness"], h["agreement"], h["structure"], h["plane_fitness"],
            min(1.0, h["rmse"] / max(overlap_distance, 1e-9)),
            max(0.0, h["above_top"] - least_above_top)]


LEAST_SUPPORT = 0.5  # kLeastAboveTopSupport (core/pipeline/hypotheses.h)


def least_above_top(record, hs):
    """The request's AlignDiagnostics::least_above_top; for a record without it, the least over
    its hypotheses (those on the map enough, when the record says)."""
    v = record.get("least_above_top")
    if v is not None:
        return v
    on = [h["above_top"] for h in hs if h.get("above_top_support", 1.0) >= LEAST_SUPPORT]
    return min(on, default=0.0)


def _ramp(v, lo, hi):
    return min(1.0, max(0.0, (v - lo) / (hi - lo)))


def previous_rule(hs):
    """The index of the hypothesis that RankHypotheses ranked first before this model: evidence
    q = ramp(agreement + structure, 1.0, 1.3) x ramp(fitness, 0.1, 0.5), ties on q broken by
    plane_fitness + 0.25 fitness, after any under 0.6 of the best grid score (a rule chosen on the
    airborne tile's runs)."""
    best_grid = max((h["grid_score"] for h in hs), default=0.0)

    def score(h):
        q = _ramp(h["agreement"] + h["structure"], 1.0, 1.3) * _ramp(h["fitness"], 0.1, 0.5)
        gated = best_grid > 0 and h["grid_score"] < 0.6 * best_grid
        return q + 1e-6 * (h["plane_fitness"] + 0.25 * h["fitness"] - (2.0 if gated else 0.0))
    return max(range(len(hs)), key=lambda i: score(hs[i])) if hs else None


def load(set_dir, row=features, width=len(FEATURES), negatives=None, keep=None, recorded=None):
    """Requests: (group, run, X [n x width], y [n] 0/1, previous rule's pick) for every request.
    row(h, overlap_distance, least_above_top) gives a hypothesis's `width` features (default: the
    model's); negatives: the negatives file (default set_dir/negatives.jsonl); keep(label): which
    negatives to take (default all); recorded: a list that gets each request's hypotheses as
    recorded, in the same order."""
    requests = []

    def add(group, run, hs, od, least, y):
        X = np.array([row(h, od, least) for h in hs], dtype=float).reshape(len(hs), width)
        requests.append((group, run, X, y, previous_rule(hs)))
        if recorded is not None:
            recorded.append(hs)

    for path in sorted(glob.glob(os.path.join(set_dir, "*", "results.json"))):
        run = os.path.basename(os.path.dirname(path))
        with open(path) as f:
            d = json.load(f)
        for t in d["trials"]:
            hs = t.get("hypotheses", [])
            add(run.split("-")[0], run, hs, t["overlap_distance"], least_above_top(t, hs),
                np.array([1.0 if h["success"] else 0.0 for h in hs]))
    neg = negatives or os.path.join(set_dir, "negatives.jsonl")
    if os.path.exists(neg):
        with open(neg) as f:
            for line in f:
                if not line.strip():
                    continue
                d = json.loads(line)
                if keep is not None and not keep(d["label"]):
                    continue
                hs = d["hypotheses"]
                add("negative", d["label"], hs, d["diagnostics"]["overlap_distance"],
                    least_above_top(d["diagnostics"], hs), np.zeros(len(hs)))
    return requests


def probabilities(w, X):
    if len(X) == 0:
        return np.zeros(0)
    s = X @ w
    m = max(0.0, s.max())
    e = np.exp(s - m)
    return e / (math.exp(-m) + e.sum())


def fit(requests, free=None, w0=None):
    """The maximum likelihood weights; only those in `free` (all by default) move from w0."""
    d = requests[0][2].shape[1]  # the features per hypothesis
    w = np.zeros(d) if w0 is None else np.array(w0, dtype=float)
    free = list(range(d)) if free is None else list(free)
    reg = np.full(d, L2)
    reg[0] = 0.0
    for _ in range(100):
        g = -reg * w
        H = -np.diag(reg)
        for _, _, X, y, *_ in requests:
            if len(X) == 0:
                continue
            p = probabilities(w, X)
            # log-likelihood of the label set: log(sum_{i in Y} p_i), or log(p_none).
            if y.sum() > 0:
                q = p * y / max((p * y).sum(), 1e-300)  # posterior over the right ones
            else:
                q = np.zeros(len(p))
            mean = p @ X
            g += q @ X - mean
            # Hessian of log-sum-exp (with the none term) minus the label term's.
            cov = (X * p[:, None]).T @ X - np.outer(mean, mean)
            H -= cov
            if y.sum() > 0:
                mq = q @ X
                H += (X * q[:, None]).T @ X - np.outer(mq, mq)
        Hf = H[np.ix_(free, free)]
        step = np.linalg.solve(Hf - 1e-9 * np.eye(len(free)), g[free])
        # Newton with step halving: never a step that lowers the penalised likelihood.
        base = log_likelihood(w, requests, reg)
        t = 1.0
        while t > 1e-6:
            trial = w.copy()
            trial[free] = w[free] - t * step
            if log_likelihood(trial, requests, reg) >= base - 1e-12:
                break
            t /= 2
        w = trial
        if np.abs(t * step).max() < 1e-8:
            break
    return w


def log_likelihood(w, requests, reg):
    """The penalised log-likelihood of the label sets (the none term where a request has none)."""
    total = -0.5 * float(reg @ (w * w))
    for _, _, X, y, *_ in requests:
        if len(X) == 0:
            continue
        p = probabilities(w, X)
        total += math.log(max(float((p * y).sum()) if y.sum() > 0 else 1.0 - float(p.sum()),
                              1e-300))
    return total


def in_stage1(request):
    group, run = request[0], request[1]
    names = run.split("-in-") if group == "negative" else [run]
    return not any(n.split("-")[0] in STAGE2_GROUPS for n in names)


def fit_staged(requests):
    """Stage 1 on the camera-map sites (the free-space weight held at 0), then stage 2."""
    first = [i for i in range(len(FEATURES)) if i not in STAGE2[1:]]
    w1 = fit([r for r in requests if in_stage1(r)], free=first)
    return fit(requests, free=STAGE2, w0=w1)


def safety_margin(w, requests):
    """The smallest delta (multiple of 0.1) with every wrong hypothesis under SAFE_BELOW."""
    delta = 0.0
    while delta < 20.0:
        shifted = w.copy()
        shifted[0] -= delta
        worst = max((p for _, _, X, y, *_ in requests
                     for p, r in zip(probabilities(shifted, X), y) if r == 0), default=0.0)
        if worst < SAFE_BELOW:
            return delta
        delta = round(delta + 0.1, 1)
    return delta


def evaluate(w, requests):
    """Per-hypothesis (p, right) pairs, best answers (by p) and the top-1 success counts."""
    pairs, best = [], []
    top_model = top_order = answered = 0
    for _, _, X, y, prev in requests:
        if len(X) == 0:
            continue
        p = probabilities(w, X)
        pairs += list(zip(p, y))
        i = int(np.argmax(p))
        best.append((p[i], y[i]))
        top_model += int(y[i] > 0)
        top_order += int(y[prev] > 0)
        answered += 1
    return pairs, best, top_model, top_order, answered


def ece(pairs):
    if not pairs:
        return float("nan"), []
    total, bins = 0.0, []
    for b in range(BINS):
        lo, hi = b / BINS, (b + 1) / BINS
        sel = [(p, y) for p, y in pairs if lo <= p < hi or (b == BINS - 1 and p == 1.0)]
        if not sel:
            bins.append((lo, hi, 0, None, None))
            continue
        mp = sum(p for p, _ in sel) / len(sel)
        my = sum(y for _, y in sel) / len(sel)
        total += len(sel) * abs(mp - my)
        bins.append((lo, hi, len(sel), mp, my))
    return total / len(pairs), bins


def summary(w, requests):
    pairs, best, top_model, top_order, answered = evaluate(w, requests)
    e_all, bins_all = ece(pairs)
    e_best, bins_best = ece(best)
    out = {"requests": len(requests), "answered": answered, "hypotheses": len(pairs),
           "top1_right_model": top_model, "top1_right_previous": top_order,
           "ece_hypotheses": e_all, "ece_best": e_best,
           "brier_hypotheses": sum((p - y) ** 2 for p, y in pairs) / max(1, len(pairs)),
           "bins_hypotheses": bins_all, "bins_best": bins_best}
    for t in THRESHOLDS:
        acc = [(p, y) for p, y in pairs if p >= t]
        out[f"at_{t}"] = {"accepted": len(acc), "wrong": sum(1 for _, y in acc if y == 0),
                          "right_best": sum(1 for p, y in best if p >= t and y > 0)}
    out["worst_wrong"] = max((p for p, y in pairs if y == 0), default=0.0)
    return out


def table(rows):
    print("| set | requests | right first answer (model / previous rule) | ECE, hypotheses | "
          "ECE, best answers | right best >= 0.5 | wrong >= 0.3 | wrong >= 0.5 | worst wrong |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s in rows:
        print(f"| {name} | {s['requests']} | {s['top1_right_model']} / {s['top1_right_previous']} | "
              f"{s['ece_hypotheses']:.3f} | {s['ece_best']:.3f} | {s['at_0.5']['right_best']} | "
              f"{s['at_0.3']['wrong']} of {s['at_0.3']['accepted']} | "
              f"{s['at_0.5']['wrong']} of {s['at_0.5']['accepted']} | {s['worst_wrong']:.3f} |")


def main(argv):
    if not argv or argv[0].startswith("-"):
        print(__doc__, file=sys.stderr)
        return 2
    root, model_out, png, cpp, single = argv[0], None, None, False, False
    i = 1
    while i < len(argv):
        if argv[i] == "--model-out":
            model_out, i = argv[i + 1], i + 2
        elif argv[i] == "--png":
            png, i = argv[i + 1], i + 2
        elif argv[i] == "--cpp":
            cpp, i = True, i + 1
        elif argv[i] == "--single-stage":
            single, i = True, i + 1
        else:
            print(f"unknown option {argv[i]}", file=sys.stderr)
            return 2
    fit_set = load(os.path.join(root, "fit"))
    if not fit_set:
        print(f"no fit runs under {root}/fit", file=sys.stderr)
        return 2
    fitted = fit(fit_set) if single else fit_staged(fit_set)
    delta = safety_margin(fitted, fit_set)
    w = fitted.copy()
    w[0] -= delta
    if cpp:
        print("{" + ", ".join(f"{v:.4f}" for v in w) + "}")
        return 0
    test_set = load(os.path.join(root, "test"))
    groups = sorted({g for g, *_ in test_set})
    rows = [("fit, maximum likelihood", summary(fitted, fit_set)),
            ("fit", summary(w, fit_set)), ("test (all)", summary(w, test_set))]
    rows += [(f"test: {g}", summary(w, [r for r in test_set if r[0] == g])) for g in groups]
    rows += [(f"fit: {g}", summary(w, [r for r in fit_set if r[0] == g]))
             for g in sorted({g for g, *_ in fit_set})]
    print("Deployed weights (" + ", ".join(FEATURES) + "): " +
          ", ".join(f"{v:+.3f}" for v in w) + f"; margin delta {delta:.1f} on the maximum "
          "likelihood fit's bias " + f"{fitted[0]:+.3f}.")
    print()
    table(rows)
    print()
    print("The same test records under the previous weights (" +
          ", ".join(f"{v:+.3f}" for v in PREVIOUS_WEIGHTS) + "):")
    print()
    prev = np.array(PREVIOUS_WEIGHTS)
    table([(f"test: {g}", summary(prev, [r for r in test_set if r[0] == g])) for g in groups])
    if model_out:
        with open(model_out, "w") as f:
            json.dump({"features": FEATURES, "weights": list(w), "fitted_weights": list(fitted),
                       "delta": delta, "l2": L2, "sets": {n: s for n, s in rows}}, f, indent=1)
    if png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, 2, figsize=(9, 4.2))
        for ax, key, title in ((axes[0], "bins_hypotheses", "every hypothesis"),
                               (axes[1], "bins_best", "best answer of each request")):
            ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls="--")
            for name, s in rows[1:3]:
                pts = [(mp, my, n) for _, _, n, mp, my in s[key] if n]
                ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o",
                        label=f"{name}, ECE {s['ece_' + key.split('_')[1]]:.3f}")
            ax.set_xlabel("predicted probability")
            ax.set_ylabel("share right")
            ax.set_title(title)
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.legend(fontsize=8, loc="upper left")
        fig.tight_layout()
        fig.savefig(png, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
