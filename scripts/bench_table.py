#!/usr/bin/python3
"""Renders the results tables of docs/benchmarks.md (and README.md's Open3D table) from the raw
results that `mapalign_peer_bench --out FILE.json` and `mapalign_pipeline_bench
--benchmark_out=FILE.json --benchmark_out_format=json` write (committed under docs/results/bench/).
Nothing in these tables is typed in: each is printed from those files (python3 stdlib only).

usage: python3 scripts/bench_table.py --table NAME [--peer PEER.json] [--pipeline PIPELINE.json]
                                     [--before EARLIER_PEER.json] [--runs LABEL=PEER.json ...]

  run        the runs behind the tables: commit, date (UTC), machine, load average, repeats
  peers      every method on every pair: successes over the repeats, errors of the median-time run,
             time and time incl. map side as median (min-max over the repeats), stages, note
  success    per method: pairs registered (at the pair's threshold; synthetic also at 3 m / 5 deg)
  ratios     peer time / mapalign default time, computed within each round (mapalign and the peers
             run interleaved, round by round), as median (min-max over the rounds): against
             mapalign's Align only (map side precomputed), against mapalign incl. the map side
             (MapIndex::Build + Align), and the peer without its map preprocessing against Align only
  readme     README.md's table: default preset vs the tutorial and the tuned Open3D RANSAC peers,
             per pair: e_t / e_r of mapalign's median run, times and ratios as min-max over the
             rounds, the peers' successful runs
  stages     mapalign_pipeline_bench: real time and stage counters per benchmark
  estimator  mapalign_pipeline_bench: BM_Estimator (RANSAC and clique on N correspondences)
  compare    mapalign/default in two peer runs (--before OLD.json --peer NEW.json): times as
             min-max over the rounds and errors of the median run, per pair, labelled by commit
  ab         every mapalign preset in several peer runs (--runs LABEL=FILE ..., e.g. interleaved
             before / after a change): the median Align time of each run, and whether every run
             of every round gave the same e_t / e_r (printed once) or "DIFFER"

A ratio > 1 means mapalign is faster. Ranges are min-max over the repeats ("72-78"); a single value
means the repeats agree to the printed precision.
"""
import argparse
import json
import math
import statistics
import sys

TUTORIAL = "open3d-ransac-fpfh"
TUNED = "open3d-ransac-fpfh-tuned"
BASE = "mapalign/default"

README_NAMES = {
    "3dmatch-redkitchen": "3DMatch redkitchen 0-4",
    "kitti00": "KITTI 00, frames 0-1, extra random rotation",
    "hdl400": "HDL-400 pair",
}


def load(path):
    with open(path) as f:
        return json.load(f)


def fmt(v, prec):
    if v is None:
        return "-"
    return f"{v:.{prec}f}"


def span(values, prec, unit=""):
    """'median (min-max)' of values, or one value when they all print the same."""
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    lo, hi, med = min(values), max(values), statistics.median(values)
    if fmt(lo, prec) == fmt(hi, prec):
        return f"{fmt(med, prec)}{unit}"
    return f"{fmt(med, prec)}{unit} ({fmt(lo, prec)}-{fmt(hi, prec)}{unit})"


def rng(values, prec, unit=""):
    """'min-max' of values (one value when they print the same)."""
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    lo, hi = fmt(min(values), prec), fmt(max(values), prec)
    return f"{lo}{unit}" if lo == hi else f"{lo}-{hi}{unit}"


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def by_pair_method(peer):
    """{pair: {method: [runs in round order]}}, pairs and methods in the order they ran."""
    voxel = {p["pair"]: p["voxel_m"] for p in peer["pairs"]}
    out = {}
    for r in peer["runs"]:
        if not r["method"].startswith("mapalign/") and not r.get("feature_voxel_m"):
            r["feature_voxel_m"] = voxel[r["pair"]]  # the PCL peer works at the pair's voxel
        out.setdefault(r["pair"], {}).setdefault(r["method"], []).append(r)
    for methods in out.values():
        for runs in methods.values():
            runs.sort(key=lambda r: r["round"])
    return out


def median_run(runs):
    """The run of median time (the lower median for an even count, as peer_bench)."""
    s = sorted(runs, key=lambda r: r["time_ms"])
    return s[(len(s) - 1) // 2]


def stages_text(r):
    if r["method"].startswith("mapalign/"):
        t = r["align_timings_ms"]
        return (f"pre {t['preprocessing']:.0f} / kp {t['keypoints']:.0f} / desc "
                f"{t['descriptors']:.0f} / match {t['matching']:.0f} / est {t['estimation']:.0f}"
                f" / ref {t['refinement']:.0f} (map side {r['build_ms']:.0f})")
    s = (f"pre {r['preprocessing_ms']:.0f} (sub-map {r['source_preprocessing_ms']:.0f}) / reg "
         f"{r['registration_ms']:.0f}")
    if r.get("refinement_ms"):
        s += f" (ICP {r['refinement_ms']:.0f})"
    return s + f" ({r['source_points']}/{r['target_points']} pts at {r['feature_voxel_m']:g} m)"


def note_text(r):
    note = r["note"].split(";")[0]
    return note


def t_run(args):
    rows = []
    if args.peer:
        p = load(args.peer)
        m = p["meta"]
        mach = m["machine"]
        la = m.get("load_average_start") or []
        le = m.get("load_average_end") or []
        rows.append([
            "mapalign_peer_bench", m["commit"], f"{m['date_utc']} - {m.get('date_utc_end', '?')}",
            f"{mach['nproc']} cores, {mach.get('cpu_model', '?')}, "
            f"{mach.get('ram_kib', 0) / 1048576:.1f} GiB",
            f"{la[0]:.2f} / {le[0]:.2f}" if la and le else "-",
            f"--repeat {m['repeat']}, {len(p['pairs'])} pairs"])
    if args.pipeline:
        g = load(args.pipeline)
        c = g["context"]
        la = c.get("load_avg") or []
        mem = c.get("mem_total", "")
        mem_gib = (f", {int(mem.split()[0]) / 1048576:.1f} GiB" if mem and mem.split()[0].isdigit()
                   else "")
        rows.append([
            "mapalign_pipeline_bench", c.get("mapalign_commit", "?"), c["date"],
            f"{c['num_cpus']} cores, {c.get('cpu_model', '?')}{mem_gib}",
            f"{la[0]:.2f} / -" if la else "-",
            f"Google Benchmark, {len(g['benchmarks'])} benchmarks"])
    return table(["bench", "commit", "date (UTC)", "machine", "load avg (1 min) start / end",
                  "run"], rows)


def t_peers(args):
    peer = load(args.peer)
    rows = []
    for pair, methods in by_pair_method(peer).items():
        for method, runs in methods.items():
            med = median_run(runs)
            ok = sum(1 for r in runs if r["success"])
            paper = ""
            if "success_3m_5deg" in med:
                paper = f"{sum(1 for r in runs if r.get('success_3m_5deg'))}/{len(runs)}"
            rows.append([
                pair, method, f"{ok}/{len(runs)}", paper, fmt(med["e_t_m"], 3),
                fmt(med["e_r_deg"], 2), span([r["time_ms"] for r in runs], 0),
                span([r["included_ms"] for r in runs], 0), stages_text(med), note_text(med)])
    return table(["pair", "method", "success", "at 3 m/5 deg", "e_t [m]", "e_r [deg]",
                  "time [ms]", "incl. map side [ms]", "stages [ms] (median run)", "note"], rows)


def t_success(args):
    peer = load(args.peer)
    data = by_pair_method(peer)
    methods = []
    for m in data.values():
        for name in m:
            if name not in methods:
                methods.append(name)
    rows = []
    for name in methods:
        real = [p for p in data if name in data[p] and not p.startswith("synthetic")]
        syn = [p for p in data if name in data[p] and p.startswith("synthetic")]

        def count(pairs, key):
            return sum(1 for p in pairs if all(r.get(key) for r in data[p][name]))

        def some(pairs, key):
            return sum(1 for p in pairs if any(r.get(key) for r in data[p][name])
                       and not all(r.get(key) for r in data[p][name]))

        flaky = some(real + syn, "success")
        rows.append([name, f"{count(real, 'success')}/{len(real)}",
                     f"{count(syn, 'success')}/{len(syn)}",
                     f"{count(syn, 'success_3m_5deg')}/{len(syn)}",
                     str(flaky) if flaky else "0"])
    return table(["method", "recorded pairs (every run)", "synthetic, 1 m / 5 deg (every run)",
                  "synthetic, 3 m / 5 deg (every run)", "pairs with mixed runs"], rows)


def round_ratios(methods, peer_name):
    """Per round: (peer / Align only, peer / incl. map side, peer w/o map pre / Align only)."""
    base = {r["round"]: r for r in methods[BASE]}
    out = []
    for r in methods[peer_name]:
        b = base.get(r["round"])
        if b is None or b["time_ms"] <= 0:
            continue
        out.append((r["time_ms"] / b["time_ms"], r["time_ms"] / b["included_ms"],
                    r["without_map_ms"] / b["time_ms"]))
    return out


def t_ratios(args):
    peer = load(args.peer)
    rows = []
    for pair, methods in by_pair_method(peer).items():
        if BASE not in methods:
            continue
        for name, runs in methods.items():
            if name.startswith("mapalign/"):
                continue
            rr = round_ratios(methods, name)
            rows.append([
                pair, name, fmt(runs[0].get("feature_voxel_m"), 3),
                span([r["time_ms"] for r in runs], 0),
                span([x[0] for x in rr], 2, "x"), span([x[1] for x in rr], 2, "x"),
                span([r["without_map_ms"] for r in runs], 0), span([x[2] for x in rr], 2, "x")])
    return table(["pair", "peer", "peer feature voxel [m]", "peer time [ms]",
                  "peer / mapalign Align only", "peer / mapalign incl. map side",
                  "peer w/o map preprocessing [ms]", "that / mapalign Align only"], rows)


def t_readme(args):
    peer = load(args.peer)
    data = by_pair_method(peer)
    voxel = {p["pair"]: p["voxel_m"] for p in peer["pairs"]}
    rows = []
    for pair in data:
        label = README_NAMES.get(pair, pair.replace("synthetic-", "synthetic site "))
        base = data[pair][BASE]
        med = median_run(base)
        e_t, e_r = f"{fmt(med['e_t_m'], 3)} m", f"{fmt(med['e_r_deg'], 2)} deg"
        row = [label, f"{voxel[pair]:g} m", e_t, e_r,
               rng([r["time_ms"] for r in base], 0, " ms"),
               rng([r["included_ms"] for r in base], 0, " ms")]
        for name in (TUTORIAL, TUNED):
            runs = data[pair].get(name, [])
            rr = round_ratios(data[pair], name) if runs else []
            ok = sum(1 for r in runs if r["success"])
            row += [rng([r["time_ms"] for r in runs], 0, " ms") + f", {ok}/{len(runs)} ok",
                    rng([x[0] for x in rr], 1, "x") + " / " + rng([x[1] for x in rr], 1, "x")]
        rows.append(row)
    return table(["pair", "voxel", "e_t", "e_r", "align time", "incl. map side",
                  "Open3D tutorial RANSAC", "ratio (Align only / incl. map)",
                  "Open3D tuned RANSAC + ICP", "ratio (Align only / incl. map)"], rows)


def gbench(args):
    g = load(args.pipeline)
    return [b for b in g["benchmarks"] if b.get("run_type", "iteration") == "iteration"]


def ms(b, key="real_time"):
    unit = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[b.get("time_unit", "ns")]
    return b[key] * unit


def t_stages(args):
    rows = []
    names = {"BM_Align/0": "BM_Align/0 (default)", "BM_Align/1": "BM_Align/1 (fpfh)",
             "BM_Align/2": "BM_Align/2 (fpfh-fgr)", "BM_Align/3": "BM_Align/3 (shot)",
             "BM_AlignPrecomputed": "BM_AlignPrecomputed (default)",
             "BM_BuildAndAlign": "BM_BuildAndAlign (default)"}
    for b in gbench(args):
        base = b["name"].split("/real_time")[0].split("/min_time")[0]
        if base.startswith("BM_Estimator"):
            continue
        parts = []
        for key, short in [("preprocessing_ms", "pre"), ("keypoints_ms", "kp"),
                           ("descriptors_ms", "desc"), ("matching_ms", "match"),
                           ("estimation_ms", "est"), ("refinement_ms", "ref")]:
            if key in b and b[key] > 0.05:
                parts.append(f"{short} {b[key]:.1f}")
        extra = []
        if "map_points" in b:
            extra.append(f"{b['descriptors']:.0f} descriptors over {b['map_points']:.0f} map points")
        if "correspondences" in b:
            extra.append(f"{b['correspondences']:.0f} correspondences")
        rows.append([names.get(base, base), f"{ms(b):.0f}", str(b["iterations"]),
                     " / ".join(parts) or "-", "; ".join(extra) or "-"])
    return table(["benchmark", "real time [ms]", "iterations", "stage counters [ms]", "sizes"],
                 rows)


def t_estimator(args):
    est = {}
    for b in gbench(args):
        if not b["name"].startswith("BM_Estimator/"):
            continue
        _, kind, n = b["name"].split("/")[:3]
        est.setdefault(int(n), {})[int(kind)] = b
    rows = []
    for n in sorted(est):
        r, c = est[n].get(0), est[n].get(1)
        rows.append([f"{n:,}".replace(",", " "), fmt(ms(r), 1) if r else "-",
                     fmt(ms(c), 1) if c else "-",
                     f"{c['vertices']:.0f} vertices" if c and "vertices" in c else "-"])
    return table(["correspondences", "RANSAC [ms]", "clique [ms]", "clique graph"], rows)


def t_compare(args):
    """mapalign/default in two peer runs (--before, then --peer): per pair, the commit, the time
    with the map side precomputed and included, and the errors of the median-time run."""
    before, after = load(args.before), load(args.peer)
    b_runs, a_runs = by_pair_method(before), by_pair_method(after)
    rows = []
    for pair, methods in a_runs.items():
        a = methods.get(BASE)
        b = b_runs.get(pair, {}).get(BASE)
        if not a or not b:
            continue
        cells = [pair]
        for runs in (b, a):
            m = median_run(runs)
            ok = sum(1 for r in runs if r["success"])
            cells += [rng([r["time_ms"] for r in runs], 0, " ms"),
                      rng([r["included_ms"] for r in runs], 0, " ms"),
                      f"{m['e_t_m']:.3f} m / {m['e_r_deg']:.2f} deg, {ok}/{len(runs)} ok"]
        rows.append(cells)
    bc, ac = before["meta"]["commit"][:7], after["meta"]["commit"][:7]
    return table(["pair", f"Align [{bc}]", f"incl. map side [{bc}]", f"e_t / e_r [{bc}]",
                  f"Align [{ac}]", f"incl. map side [{ac}]", f"e_t / e_r [{ac}]"], rows)


def t_ab(args):
    """Each mapalign preset's median Align time per labelled run, and whether all runs agree."""
    runs = [(label, by_pair_method(load(path))) for label, path in
            (r.split("=", 1) for r in args.runs)]
    labels = list(dict.fromkeys(label for label, _ in runs))
    rows, ratios = [], []
    for pair, methods in runs[0][1].items():
        for method in methods:
            if not method.startswith("mapalign/"):
                continue
            per_run = [r.get(pair, {}).get(method, []) for _, r in runs]
            if not all(per_run):
                continue
            if len(labels) == 2:
                total = {lb: sum(statistics.median(x["time_ms"] for x in rs)
                                 for (l, _), rs in zip(runs, per_run) if l == lb)
                         for lb in labels}
                ratios.append(total[labels[1]] / total[labels[0]])
            answers = {(fmt(x["e_t_m"], 4), fmt(x["e_r_deg"], 3), x["success"])
                       for rs in per_run for x in rs}
            m = median_run(per_run[0])
            if len(answers) != 1:
                same = "DIFFER"
            elif m["e_t_m"] is None:
                same = "no answer"
            else:
                same = f"{m['e_t_m']:.3f} m / {m['e_r_deg']:.2f} deg"
            rows.append([pair, method.split("/", 1)[1]] +
                        [f"{statistics.median(x['time_ms'] for x in rs):.0f}" for rs in per_run] +
                        [same])
    out = table(["pair", "preset"] + [f"{label} [ms]" for label, _ in runs] +
                ["e_t / e_r (every run)"], rows)
    if ratios:
        gmean = math.exp(sum(math.log(r) for r in ratios) / len(ratios))
        out += (f"\n\n{labels[1]} / {labels[0]} time (a row's medians summed per label), over the "
                f"{len(ratios)} rows: geometric mean {gmean:.2f}, range {min(ratios):.2f}-"
                f"{max(ratios):.2f}.")
    return out


TABLES = {"ab": t_ab, "run": t_run, "compare": t_compare, "peers": t_peers, "success": t_success, "ratios": t_ratios,
          "readme": t_readme, "stages": t_stages, "estimator": t_estimator}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--table", required=True, choices=sorted(TABLES))
    ap.add_argument("--peer", help="mapalign_peer_bench --out JSON")
    ap.add_argument("--pipeline", help="mapalign_pipeline_bench --benchmark_out JSON")
    ap.add_argument("--before", help="compare: the earlier mapalign_peer_bench JSON")
    ap.add_argument("--runs", nargs="+", metavar="LABEL=FILE",
                    help="ab: labelled mapalign_peer_bench JSONs, in the order they ran")
    args = ap.parse_args()
    if args.table == "compare" and not args.before:
        ap.error("--table compare needs --before")
    if args.table == "ab":
        if not args.runs or any("=" not in r for r in args.runs):
            ap.error("--table ab needs --runs LABEL=FILE ...")
        print(t_ab(args))
        return 0
    needs = "pipeline" if args.table in ("stages", "estimator") else "peer"
    if args.table != "run" and not getattr(args, needs):
        ap.error(f"--table {args.table} needs --{needs}")
    print(TABLES[args.table](args))


if __name__ == "__main__":
    sys.exit(main())
