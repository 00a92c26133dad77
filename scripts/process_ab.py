#!/usr/bin/python3
"""Whole-process times of two or more builds on the tile, the builds taking turns per round:
`mapalign index` of the tile (the map side, saved), `mapalign register --map-index` of one sub-map
with `--grid only` and with `--grid auto` (index load included: what a one-off command costs), and
`mapalign-server` started on the tile with a warm cache until it logs the map READY (its load_ms)
and, where the build logs it, the descriptor index built after READY.

Writes one JSON line per measurement to OUT/process.jsonl; `--table OUT/process.jsonl` renders
the medians per build.

usage: python3 scripts/process_ab.py OUT LABEL=BUILD_DIR LABEL=BUILD_DIR [...]
         (env: MAP, the tile's map; SUBMAP, a sub-map of it; ROUNDS, default 3)
       python3 scripts/process_ab.py --table OUT/process.jsonl
"""
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

MEASURES = ["index", "register --grid only", "register --grid auto", "server READY",
            "server descriptor index built"]


def timed(cmd):
    """Wall time [ms] of a command that must succeed."""
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return (time.monotonic() - t0) * 1000.0


def server_times(build, map_path, cache, port):
    """(load_ms of READY, ms of the descriptor index build after it, or None when the build logs
    none within 20 s of READY) from the server's log; the server is then stopped."""
    log = os.path.join(cache, "server.log")
    with open(log, "w") as f:
        p = subprocess.Popen([f"{build}/server/mapalign-server", "--insecure", "--listen",
                              f"127.0.0.1:{port}", "--map", f"tile={map_path}", "--cache-dir",
                              cache], stdout=f, stderr=subprocess.STDOUT)
    ready = warm = None
    t_ready = None
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline:
            text = open(log).read()
            m = re.search(r"state=READY from_cache=(\w+).*load_ms=(\d+)", text)
            if m and ready is None:
                ready, from_cache, t_ready = float(m.group(2)), m.group(1), time.monotonic()
            w = re.search(r"descriptor index built ms=(\d+)", text)
            if w:
                warm = float(w.group(1))
                break
            if t_ready is not None and time.monotonic() - t_ready > 20:
                break
            time.sleep(0.05)
    finally:
        p.terminate()
        p.wait(timeout=60)
    if ready is None:
        raise RuntimeError(f"{build}: no READY in {log}")
    return ready, warm, from_cache == "true"


def run(out, builds):
    map_path = os.environ.get("MAP", "runs/crossview/lidar-1/map.pcd")
    submap = os.environ.get("SUBMAP", "runs/request-ab/lidar-1-21.pcd")
    rounds = int(os.environ.get("ROUNDS", "3"))
    os.makedirs(out, exist_ok=True)
    work = tempfile.mkdtemp(prefix="process-ab-")
    rows = []
    try:
        for label, build in builds:  # each build's own cache, filled by a first start
            cache = os.path.join(work, label)
            os.makedirs(cache)
            server_times(build, map_path, cache, 50790)
        for rnd in range(1, rounds + 1):
            for label, build in builds:
                tool = f"{build}/tools/mapalign"
                idx = os.path.join(work, f"{label}.idx")
                version = subprocess.run([tool, "--version"], check=True, capture_output=True,
                                         text=True).stdout.strip()
                m = {"index": timed([tool, "index", "--map", map_path, "--out", idx, "--quiet"])}
                for mode in ("only", "auto"):
                    m[f"register --grid {mode}"] = timed(
                        [tool, "register", "--map-index", idx, "--submap", submap, "--grid", mode,
                         "--min-confidence", "0", "--json"])
                ready, warm, from_cache = server_times(build, map_path,
                                                       os.path.join(work, label), 50790)
                if not from_cache:
                    raise RuntimeError(f"{label}: the server did not use its cache")
                m["server READY"] = ready
                if warm is not None:
                    m["server descriptor index built"] = ready + warm
                rows.append({"build": label, "version": version, "round": rnd, "ms": m})
                print(json.dumps(rows[-1]), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    with open(os.path.join(out, "process.jsonl"), "w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    return 0


def table(path):
    rows = [json.loads(line) for line in open(path) if line.strip()]
    builds = list(dict.fromkeys(r["build"] for r in rows))
    print("| measure | " + " | ".join(f"{b} [ms]" for b in builds) + " |")
    print("|---|" + "---|" * len(builds))
    for m in MEASURES:
        cells = []
        for b in builds:
            v = [r["ms"][m] for r in rows if r["build"] == b and m in r["ms"]]
            cells.append(f"{statistics.median(v):.0f}" if v else "-")
        print(f"| {m} | " + " | ".join(cells) + " |")
    versions = {r["build"]: r["version"] for r in rows}
    rounds = max(r["round"] for r in rows)
    print()
    print(f"Medians over {rounds} rounds; builds: "
          + ", ".join(f"{b} = {versions[b]}" for b in builds) + ".")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--table":
        sys.exit(table(sys.argv[2]))
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(run(sys.argv[1], [tuple(a.split("=", 1)) for a in sys.argv[2:]]))
