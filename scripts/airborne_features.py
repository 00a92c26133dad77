#!/usr/bin/python3
"""Can the position spread of a hypothesis's covariance make the confidence model confident on
airborne LiDAR maps without confident wrong answers? An analysis (docs/evaluation.md,
Calibration), not the deployed model.

The model of scripts/fit_confidence.py, all weights fitted on the simulated airborne survey alone
(als-1 to -3 and the fit negatives that name an airborne run), with its own margin (every wrong
hypothesis of that fit set under 0.45), tested on the survey's new seeds (als-4, -5), the ground
runs over the real tile (lidar-1 to -6) and the test negatives that name an airborne run; with
these feature sets:
  base:       the deployed model's seven features;
  anisotropy: + log10(position_sd_max / position_sd_min), how much more the placement can slide in
              its least constrained direction than in its best;
  spread:     + log10(position_sd_max / overlap_distance);
  both:       + both.
A hypothesis without a covariance gets anisotropy 1 and spread 3 (as unconstrained as recorded
ones get). The negatives' covariances come from their `register --json` records.

Input: AIR, the records of `ONLY=airborne bash scripts/calibration_eval.sh AIR` (AIR/fit/als-*,
AIR/test/{als,lidar}-*: `mapalign eval` results.json with position_sd_max/min), and CAL, the
calibration records (CAL/{fit,test}/negatives.jsonl).

usage: python3 scripts/airborne_features.py AIR CAL
  prints the table of docs/evaluation.md and the errors of the tile's wrong hypotheses.
"""
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fit_confidence as fc  # noqa: E402

VARIANTS = ("base", "anisotropy", "spread", "both")
NEAR_MISS = 8.0  # [m] and [deg]: a wrong hypothesis within this of the truth is a near miss
AIRBORNE_GROUPS = ("als", "lidar")  # run groups whose map is airborne LiDAR


def spread_features(sd_max, sd_min, overlap_distance):
    """(anisotropy, spread) of a position spread; the unconstrained values without one."""
    if sd_max is None or sd_min is None or not (sd_max > 0 and sd_min > 0):
        return 1.0, 3.0
    return math.log10(sd_max / sd_min), math.log10(sd_max / overlap_distance)


def covariance_spread(h):
    """(sd_max, sd_min) of a hypothesis's position: recorded by `mapalign eval`, or from the
    covariance of a `register --json` record; Nones without either."""
    if "position_sd_max" in h:
        return h["position_sd_max"], h.get("position_sd_min")
    c = h.get("covariance")
    if not c:
        return None, None
    ev = np.linalg.eigvalsh(np.array(c, dtype=float).reshape(6, 6)[:3, :3])
    return math.sqrt(max(ev.max(), 0.0)), math.sqrt(max(ev.min(), 0.0))


EXTRA = {"base": 0, "anisotropy": 1, "spread": 1, "both": 2}  # features added by each variant


def row_of(variant):
    """The feature row of a hypothesis under `variant`: the model's, then the variant's own."""
    def row(h, overlap_distance, least):
        a, s = spread_features(*covariance_spread(h), overlap_distance)
        return fc.features(h, overlap_distance, least) + {
            "base": [], "anisotropy": [a], "spread": [s], "both": [a, s]}[variant]
    return row


def airborne(label):
    return any(n.split("-")[0] in AIRBORNE_GROUPS for n in label.split("-in-"))


def load(air_set, negatives, variant):
    """The requests of `air_set` and the airborne negatives of `negatives` with the variant's
    features, and each request's hypotheses as recorded (in the same order)."""
    recorded = []
    requests = fc.load(air_set, row=row_of(variant), width=len(fc.FEATURES) + EXTRA[variant],
                       negatives=negatives, keep=airborne, recorded=recorded)
    return requests, recorded


def main(argv):
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    air, cal = argv
    print("| features | set | requests | right first answer | right best >= 0.5 | wrong >= 0.5 | "
          "ECE, best answers | worst wrong |")
    print("|---|---|---|---|---|---|---|---|")
    confident_wrong = {}  # variant: (run, e_t, e_r) of the tile's wrong hypotheses at >= 0.5
    for variant in VARIANTS:
        fit_set, _ = load(os.path.join(air, "fit"), os.path.join(cal, "fit", "negatives.jsonl"),
                          variant)
        test_set, recorded = load(os.path.join(air, "test"),
                                  os.path.join(cal, "test", "negatives.jsonl"), variant)
        w = fc.fit(fit_set)
        w[0] -= fc.safety_margin(w, fit_set)
        confident_wrong[variant] = [
            (r[1], h["e_t"], h["e_r_deg"]) for r, hs in zip(test_set, recorded) if r[0] == "lidar"
            for p, h in zip(fc.probabilities(w, r[2]), hs) if p >= 0.5 and not h["success"]]
        sets = [("fit: als", [r for r in fit_set if r[0] == "als"])]
        sets += [(f"test: {g}", [r for r in test_set if r[0] == g])
                 for g in ("als", "lidar", "negative")]
        for name, requests in sets:
            s = fc.summary(w, requests)
            print(f"| {variant} | {name} | {s['requests']} | {s['top1_right_model']} | "
                  f"{s['at_0.5']['right_best']} | {s['at_0.5']['wrong']} of "
                  f"{s['at_0.5']['accepted']} | {s['ece_best']:.3f} | {s['worst_wrong']:.3f} |")
    # Where the tile's wrong hypotheses lie: the features see a near miss as a right placement.
    tile = [h for r, hs in zip(test_set, recorded) if r[0] == "lidar" for h in hs]
    right = [h["e_t"] for h in tile if h["success"]]
    near = sum(1 for h in tile if not h["success"] and h["e_t"] < NEAR_MISS
               and h["e_r_deg"] < NEAR_MISS)
    far = len(tile) - len(right) - near
    print()
    for variant in VARIANTS:
        wrong = confident_wrong[variant]
        if not wrong:
            continue
        runs = sorted({run for run, *_ in wrong})
        print(f"- {variant}: the tile's {len(wrong)} wrong hypotheses at 0.5 or more lie "
              f"{min(e for _, e, _ in wrong):.1f}-{max(e for _, e, _ in wrong):.1f} m and "
              f"{min(r for *_, r in wrong):.1f}-{max(r for *_, r in wrong):.1f} deg from the "
              "truth; by run: " +
              ", ".join(f"{run} {sum(1 for x in wrong if x[0] == run)}" for run in runs) + ".")
    print()
    print(f"On the tile: {len(right)} right hypotheses (e_t median {np.median(right):.2f} m, "
          f"90th percentile {np.percentile(right, 90):.2f} m), {near} wrong ones within "
          f"{NEAR_MISS:.0f} m and {NEAR_MISS:.0f} deg of the truth, {far} farther.")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
