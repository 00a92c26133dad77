#!/usr/bin/python3
"""Plots and tables of a `mapalign eval` run (results.json).

Writes, beside results.json or into --out:
  errors_over_k.png   e_t and e_r of the best hypothesis over k, one column per set-up (Fig. 5 of
                      Gawel et al.); median over the trials, failures (no answer) drawn at the cap
  success_over_k.png  share of successful trials over k (the reliability threshold dashed)
  tables.md           Table II (fewest scans for reliable registration) and Table III (mean and
                      std of each module's time)

The plots need Debian's python3-matplotlib (scripts/install-deps.sh installs it); --tables-only
does not.
usage: python3 scripts/plot_eval.py RESULTS.json [--out DIR]
       python3 scripts/plot_eval.py RESULTS.json --tables-only   (prints tables.md, writes nothing)
       python3 scripts/plot_eval.py RESULTS.json --table II|III  (prints that table, writes nothing)
"""
import argparse
import json
import math
import os
import statistics
import sys

SETUPS = ["basic", "intermediate", "complex"]
STAGES = ["preprocessing", "keypoints", "descriptors", "matching", "estimation", "refinement",
          "total"]
CAP_T = 100.0  # [m] where a missing or huge e_t is drawn
CAP_R = 180.0  # [deg]


def load(path):
    with open(path) as f:
        r = json.load(f)
    if r.get("format") != "mapalign-eval":
        sys.exit(f"{path}: not a mapalign-eval results file")
    return r


def presets_in_order(r):
    seen = []
    for s in r["summaries"]:
        if s["preset"] not in seen:
            seen.append(s["preset"])
    return seen


def series(r, preset, setup, key, cap):
    by_k = {}
    for t in r["trials"]:
        if t["preset"] != preset or t["setup"] != setup:
            continue
        v = t[key]
        v = cap if v is None or not math.isfinite(v) else min(v, cap)
        by_k.setdefault(t["k"], []).append(v)
    ks = sorted(by_k)
    return ks, [statistics.median(by_k[k]) for k in ks]


def pyplot():
    """matplotlib's pyplot on the Agg backend (imported here: the tables need no matplotlib)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_errors(r, out):
    plt = pyplot()
    setups = [s for s in SETUPS if any(x["setup"] == s for x in r["summaries"])]
    presets = presets_in_order(r)
    fig, axes = plt.subplots(2, len(setups), figsize=(5.5 * len(setups), 8), squeeze=False,
                             sharex=True)
    cmap = plt.get_cmap("tab20")
    for col, setup in enumerate(setups):
        for row, (key, cap, thr, label) in enumerate(
                [("e_t", CAP_T, r["params"]["max_translation_error"], "e_t [m]"),
                 ("e_r_deg", CAP_R, r["params"]["max_rotation_error_deg"], "e_r [deg]")]):
            ax = axes[row][col]
            for i, p in enumerate(presets):
                ks, ys = series(r, p, setup, key, cap)
                if ks:
                    ax.plot(ks, ys, marker="o", ms=3, lw=1.2, color=cmap(i % 20), label=p)
            ax.axhline(thr, color="k", ls="--", lw=0.8)
            ax.set_yscale("log")
            ax.set_ylabel(label)
            if row == 0:
                ax.set_title(f"{r['scene']}: {setup}")
            else:
                ax.set_xlabel("scans in the local map (k)")
            ax.grid(True, which="both", alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="upper right", ncol=2)
    fig.suptitle(f"median error of the best hypothesis over {r['params']['trials']} trials "
                 f"(no answer drawn at {CAP_T:.0f} m / {CAP_R:.0f} deg)", fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "errors_over_k.png"), dpi=110)
    plt.close(fig)


def plot_success(r, out):
    plt = pyplot()
    setups = [s for s in SETUPS if any(x["setup"] == s for x in r["summaries"])]
    fig, axes = plt.subplots(1, len(setups), figsize=(5.5 * len(setups), 4), squeeze=False,
                             sharey=True)
    cmap = plt.get_cmap("tab20")
    for col, setup in enumerate(setups):
        ax = axes[0][col]
        for i, s in enumerate(x for x in r["summaries"] if x["setup"] == setup):
            ax.plot(s["ks"], s["success_rate"], marker="o", ms=3, lw=1.2, color=cmap(i % 20),
                    label=s["preset"])
        ax.axhline(r["params"]["reliable_fraction"], color="k", ls="--", lw=0.8)
        ax.set_title(f"{r['scene']}: {setup}")
        ax.set_xlabel("scans in the local map (k)")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel("successful trials")
    axes[0][-1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "success_over_k.png"), dpi=110)
    plt.close(fig)


def reliable_cell(s, last_k):
    """A Table II cell: a summary's first reliable k, the k it is reliable from if later, or N/A."""
    if s is None or s["min_scans"] is None:
        return "N/A"
    if s["reliable_from"] is None:
        return f"{s['min_scans']} (not at {last_k})"
    if s["reliable_from"] != s["min_scans"]:
        return f"{s['min_scans']} ({s['reliable_from']})"
    return str(s["min_scans"])


def table_ii(r):
    """Table II (first reliable k per configuration and set-up) with the line above it."""
    presets = presets_in_order(r)
    setups = [s for s in SETUPS if any(x["setup"] == s for x in r["summaries"])]
    p = r["params"]
    lines = [f"k = {', '.join(map(str, r['ks']))}; {p['trials']} trials per k; success "
             f"e_t <= {p['max_translation_error']:g} m and e_r <= {p['max_rotation_error_deg']:g} deg; "
             f"reliable: >= {100 * p['reliable_fraction']:.0f} % of trials. "
             "Cell: first reliable k (reliable from k on, if different); N/A: never.", "",
             "| configuration | " + " | ".join(setups) + " |",
             "|---|" + "---|" * len(setups)]
    by = {(s["preset"], s["setup"]): s for s in r["summaries"]}
    for pr in presets:
        cells = [reliable_cell(by.get((pr, su)), r["ks"][-1]) for su in setups]
        lines.append(f"| {pr} | " + " | ".join(cells) + " |")
    return lines


def table_iii(r):
    """Table III (mean and std of each module's time per configuration) with the line below it."""
    lines = ["| configuration | " + " | ".join(STAGES) + " | success |",
             "|---|" + "---|" * (len(STAGES) + 1)]
    for pr in presets_in_order(r):
        ts = [t for t in r["trials"] if t["preset"] == pr and t["timings_ms"]["total"] > 0]
        ok = sum(1 for t in r["trials"] if t["preset"] == pr and t["success"])
        n = sum(1 for t in r["trials"] if t["preset"] == pr)
        cells = []
        for st in STAGES:
            v = [t["timings_ms"][st] for t in ts]
            if not v:
                cells.append("-")
                continue
            sd = statistics.pstdev(v) if len(v) > 1 else 0.0
            cells.append(f"{statistics.mean(v):.0f} ± {sd:.0f}")
        lines.append(f"| {pr} | " + " | ".join(cells) + f" | {ok}/{n} |")
    lines += ["", f"{len(r['trials'])} registrations, {r['index_builds']} map indexes, "
              f"{r['wall_seconds'] / 60:.1f} min wall on {r['machine']['cores']} cores."]
    return lines


def tables(r):
    """tables.md: Table II and Table III under their headings."""
    lines = [f"### {r['scene']}: fewest scans for reliable registration (Table II)", ""]
    lines += table_ii(r)
    lines += ["", f"### {r['scene']}: time per module [ms], mean ± std over every trial "
              "(Table III)", ""]
    lines += table_iii(r) + [""]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("results")
    ap.add_argument("--out", help="folder for the PNGs and tables.md (default: beside results)")
    ap.add_argument("--tables-only", action="store_true",
                    help="print tables.md and write nothing (scripts/figures.sh check)")
    ap.add_argument("--table", choices=["II", "III"],
                    help="print that table alone and write nothing (docs/evaluation.md)")
    a = ap.parse_args()
    r = load(a.results)
    if a.table:
        print("\n".join(table_ii(r) if a.table == "II" else table_iii(r)))
        return
    if a.tables_only:
        print(tables(r), end="")
        return
    out = a.out or os.path.dirname(os.path.abspath(a.results))
    os.makedirs(out, exist_ok=True)
    plot_errors(r, out)
    plot_success(r, out)
    with open(os.path.join(out, "tables.md"), "w") as f:
        f.write(tables(r))
    print(f"wrote {out}/errors_over_k.png, success_over_k.png, tables.md")


if __name__ == "__main__":
    main()
