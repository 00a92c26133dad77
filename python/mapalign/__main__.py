"""python3 -m mapalign: the Python side of `mapalign-client` for maps, info, upload and align.

usage: python3 -m mapalign [--server HOST:PORT] [--token T | --token-file F] [--ca FILE] [--tls]
                           [--cert FILE --key FILE] COMMAND [options]
  maps  [--json]
  info  --map-id ID [--json]
  upload --map-id ID --map FILE                     (.pcd or .ply)
  align --map-id ID --submap FILE [--preset P] [--voxel-size M] [--max-hypotheses N]
        [--min-confidence C] [--seed N] [--estimator ransac|fgr|clique] [--gravity X,Y,Z]
        [--prior X,Y,Z,R] [--grid auto|only|off] [--timeout S] [--json]
                                                    --json prints what `mapalign-client align
                                                    --json` prints
Exit codes as mapalign-client's: 0 done, 2 bad input (flags, file, or refused by the server as
invalid, unknown or unauthorised), 3 the server or the network failed.
"""
import argparse
import json
import sys

import grpc

from . import Client, MapAlignError, read_cloud

_BAD_INPUT = {grpc.StatusCode.INVALID_ARGUMENT, grpc.StatusCode.NOT_FOUND,
              grpc.StatusCode.ALREADY_EXISTS, grpc.StatusCode.OUT_OF_RANGE,
              grpc.StatusCode.UNAUTHENTICATED, grpc.StatusCode.PERMISSION_DENIED}


def _numbers(n):
    def parse(text):
        try:
            v = [float(x) for x in text.split(",")]
        except ValueError:
            v = []
        if len(v) != n:
            raise argparse.ArgumentTypeError(f"'{text}' is not {n} comma-separated numbers")
        return v
    return parse


def _parser():
    ap = argparse.ArgumentParser(prog="python3 -m mapalign", description=__doc__.split("\n")[0])
    ap.add_argument("--server", default="127.0.0.1:50051")
    ap.add_argument("--token")
    ap.add_argument("--token-file", help="the bearer token on the file's first line")
    ap.add_argument("--ca")
    ap.add_argument("--tls", action="store_true", help="TLS with the system's CA roots")
    ap.add_argument("--cert")
    ap.add_argument("--key")
    sub = ap.add_subparsers(dest="command", required=True)
    m = sub.add_parser("maps")
    m.add_argument("--json", action="store_true")
    i = sub.add_parser("info")
    i.add_argument("--map-id", required=True)
    i.add_argument("--json", action="store_true")
    u = sub.add_parser("upload")
    u.add_argument("--map-id", required=True)
    u.add_argument("--map", required=True)
    a = sub.add_parser("align")
    a.add_argument("--map-id", required=True)
    a.add_argument("--submap", required=True)
    a.add_argument("--preset")
    a.add_argument("--voxel-size", type=float)
    a.add_argument("--max-hypotheses", type=int)
    a.add_argument("--min-confidence", type=float)
    a.add_argument("--seed", type=int, default=42)  # as mapalign-client (and the offline tool)
    a.add_argument("--estimator", choices=["ransac", "fgr", "clique"])
    a.add_argument("--gravity", type=_numbers(3))
    a.add_argument("--prior", type=_numbers(4))
    a.add_argument("--grid", choices=["auto", "only", "off"])
    a.add_argument("--timeout", type=float, default=120.0)
    a.add_argument("--json", action="store_true")
    return ap


def _run(args):
    token = args.token
    if args.token_file:
        try:
            with open(args.token_file) as f:
                token = f.readline().strip()
        except OSError as e:
            print(f"mapalign: {e}", file=sys.stderr)
            return 2
    with Client(args.server, token=token, ca=args.ca, cert=args.cert, key=args.key, tls=args.tls,
                timeout=getattr(args, "timeout", 120.0)) as c:
        if args.command == "maps":
            maps = c.maps()
            if args.json:
                print(json.dumps(maps, separators=(",", ":"), sort_keys=True))
            for m in [] if args.json else maps:
                print(f"{m['map_id']:20s} {m['state']:8s} {100 * m['progress']:5.0f}%  "
                      f"{m['input_points']:9d} points  {m['source']}")
        elif args.command == "info":
            m = c.info(args.map_id)
            print(json.dumps(m, separators=(",", ":"), sort_keys=True) if args.json else
                  f"{m['map_id']} {m['state']} {m['input_points']} points, "
                  f"{m['descriptors']} descriptors, voxel {m['voxel_size']} m")
        elif args.command == "upload":
            try:
                points = read_cloud(args.map)
            except (OSError, ValueError) as e:
                print(f"mapalign: {e}", file=sys.stderr)
                return 2
            m = c.upload_map(args.map_id, points)
            print(f"{m['map_id']} {m['state']}: {m['input_points']} points")
        else:
            try:
                points = read_cloud(args.submap)
            except (OSError, ValueError) as e:
                print(f"mapalign: {e}", file=sys.stderr)
                return 2
            r = c.align(points, args.map_id, preset=args.preset, voxel_size=args.voxel_size,
                        max_hypotheses=args.max_hypotheses, min_confidence=args.min_confidence,
                        seed=args.seed, estimator=args.estimator, gravity=args.gravity,
                        prior=args.prior, grid=args.grid)
            if args.json:
                print(json.dumps(r.to_json(), separators=(",", ":"), sort_keys=True))
                return 0
            print(f"map {r.map_id}, preset {r.preset}, request {r.request_id}: {len(r)} hypotheses "
                  f"({r.diagnostics['correspondences']} correspondences)")
            for n, h in enumerate(r):
                print(f"#{n + 1} probability {h.confidence:.3f} ({h.source}; inliers {h.inliers}, "
                      f"fitness {h.fitness:.3f}, rmse {h.rmse:.3f} m)")
                for row in h.T:
                    print("   " + " ".join(f"{v:12.6f}" for v in row))
            if not r:
                print("no confident answer")
    return 0


def main(argv=None):
    args = _parser().parse_args(argv)
    try:
        return _run(args)
    except MapAlignError as e:
        print(f"mapalign: server: {e}", file=sys.stderr)
        return 2 if e.code in _BAD_INPUT else 3
    except OSError as e:  # a TLS file that cannot be read
        print(f"mapalign: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
