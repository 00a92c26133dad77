#!/usr/bin/python3
"""docs/deployment.md's table of the container demo, from scripts/container_demo.sh results.

Each file (docs/results/container/*.json) is the RESULTS file of one run of the script, with a
"label" key added naming the run (machine state, cold or cached). Times are seconds of wall time.

usage: python3 scripts/container_table.py FILE...
"""
import json
import sys


def main(paths):
    print("| run | image | base image (debootstrap) | image build | image size | Prometheus image "
          "| demo (topology) | restart to SERVING | robots right | index from cache, fused map "
          "from snapshot |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for p in paths:
        with open(p) as f:
            r = json.load(f)
        base = f"{r['base_image_s']} s" if r["base_image_s"] else "present"
        restart = "yes, yes" if r["index_from_cache"] and r["fused_from_snapshot"] else "no"
        print(f"| {r['label']} | {r['image_build']} | {base} | {r['image_build_s']} s | "
              f"{r['image_mb']} MB | {r['prometheus_build_s']} s, {r['prometheus_image_mb']} MB | "
              f"{r['demo_s']} s | {r['restart_serving_s']} s | {r['robots_right']} of "
              f"{r['robots']} | {restart} ({r['snapshot_robot_voxels']:,} robot voxels) |")


if __name__ == "__main__":
    main(sys.argv[1:])
