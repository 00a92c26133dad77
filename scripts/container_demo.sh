#!/usr/bin/env bash
# The docker-compose demo (docker-compose.yml) in real containers, with podman and podman-compose
# from Debian instead of a Docker engine:
#   1. the debian:12 base image, made with debootstrap when missing (no registry but Debian's);
#   2. the project's image (Dockerfile) and a Prometheus image (deploy/prometheus/Dockerfile);
#   3. the compose topology: the site simulated once, the server, three robots localising through
#      Localize, Prometheus scraping the server;
#   4. mid-session the server container is killed (SIGKILL) and started again: its map index must
#      come from the cache volume and its fused map from its last snapshot; the robots start new
#      sessions;
#   5. the fused map and its traversability grid are fetched from the server.
# Exits 0 only when every robot's final answer is right (3 m / 5 deg against its run's ground
# truth), the restarted server used its cache and snapshot, and Prometheus scraped the server.
#
#   bash scripts/container_demo.sh                          # the image compiles the project
#   IMAGE_BUILD=prebuilt bash scripts/container_demo.sh     # the image takes BUILD_DIR's binaries
#
# Environment: IMAGE_BUILD (full|prebuilt, default full; prebuilt needs binaries built on Debian
# 12 in BUILD_DIR, default build), OUT (default out/container-demo), DEMO_TIMEOUT (seconds for the
# topology's run, default 1200), KEEP=1 (leave the stack running), RESULTS (a JSON file the
# measured figures are written to; default $OUT/results.json). Run as root.
#
# This sandbox needs (and the script writes, in $OUT/containers.conf, passed as CONTAINERS_CONF):
# runc (crun refuses hybrid cgroups), cgroupfs, host networking for builds, and default ulimits at
# or below the host's hard limits.
set -euo pipefail
cd "$(dirname "$0")/.."
IMAGE_BUILD="${IMAGE_BUILD:-full}"
BUILD_DIR="${BUILD_DIR:-build}"
OUT="${OUT:-out/container-demo}"
DEMO_TIMEOUT="${DEMO_TIMEOUT:-1200}"
RESULTS="${RESULTS:-$OUT/results.json}"
PROJECT=mapalign-demo
case "$IMAGE_BUILD" in full|prebuilt) ;; *) echo "container_demo: IMAGE_BUILD must be full or prebuilt" >&2; exit 2 ;; esac
[ "$(id -u)" = 0 ] || { echo "container_demo: run as root (rootful podman)" >&2; exit 2; }
say() { printf '\n== %s\n' "$*"; }
die() { echo "container_demo: $*" >&2; exit 1; }
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.0f", b - a }'; }

# 0. Tools (Debian packages, listed in scripts/install-deps.sh).
MAPALIGN_DEPS=container bash scripts/install-deps.sh
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"

# 1. podman's settings for this machine.
hard_n="$(ulimit -Hn)"; hard_u="$(ulimit -Hu)"
[ "$hard_n" = unlimited ] && hard_n=1048576
[ "$hard_u" = unlimited ] && hard_u=32768
# Above 32768 processes runc's setrlimit is refused here even below the hard limit.
[ "$hard_u" -gt 32768 ] && hard_u=32768
cat > "$OUT/containers.conf" <<EOF
[containers]
netns = "host"
default_ulimits = ["nofile=$hard_n:$hard_n", "nproc=$hard_u:$hard_u"]
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
EOF
export CONTAINERS_CONF="$OUT/containers.conf"
compose=(podman-compose -p "$PROJECT" -f docker-compose.yml)
cleanup() {
  local rc=$?
  trap - EXIT
  if [ "${KEEP:-0}" != 1 ]; then "${compose[@]}" down >/dev/null 2>&1 || true; fi
  rm -rf deploy/prebuilt
  exit "$rc"
}
trap cleanup EXIT

# 2. The base image.
t0="$(now)"
base_s=0
if ! podman image exists localhost/debian:12; then
  say "making the debian:12 base image with debootstrap (minbase, bookworm)"
  rootfs="$OUT/rootfs"
  rm -rf "$rootfs"
  debootstrap --variant=minbase bookworm "$rootfs" http://deb.debian.org/debian >"$OUT/debootstrap.log" 2>&1 \
    || { tail -20 "$OUT/debootstrap.log" >&2; die "debootstrap failed"; }
  rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*
  tar -C "$rootfs" -c . | podman import - debian:12 >/dev/null
  rm -rf "$rootfs"
  base_s="$(since "$t0")"
fi
podman image exists localhost/debian:12-slim || podman tag localhost/debian:12 localhost/debian:12-slim

# 3. The images.
build_args=()
if [ "$IMAGE_BUILD" = prebuilt ]; then
  rm -rf deploy/prebuilt && mkdir -p deploy/prebuilt
  for b in server/mapalign-server client/mapalign-client client/mapalign-load tools/mapalign; do
    [ -x "$BUILD_DIR/$b" ] || die "$BUILD_DIR/$b not built (IMAGE_BUILD=prebuilt)"
    cp "$BUILD_DIR/$b" deploy/prebuilt/
  done
  build_args=(--build-arg MAPALIGN_PREBUILT=deploy/prebuilt)
fi
say "building mapalign:dev ($IMAGE_BUILD) and mapalign-prometheus:dev (log: $OUT/build.log)"
t0="$(now)"
# The last commit that changed what the image is built from: a commit of docs or tests alone keeps
# the compiled layer.
commit="$(git log -1 --format=%h --abbrev=12 -- CMakeLists.txt cmake core proto server client tools \
  deploy 2>/dev/null || true)"
commit="${commit:-unknown}"
podman build --pull=never "${build_args[@]}" --build-arg "MAPALIGN_COMMIT=$commit" -t mapalign:dev -f Dockerfile . >"$OUT/build.log" 2>&1 \
  || { tail -30 "$OUT/build.log" >&2; die "podman build of mapalign:dev failed"; }
image_s="$(since "$t0")"
t0="$(now)"
podman build --pull=never -t mapalign-prometheus:dev deploy/prometheus >>"$OUT/build.log" 2>&1 \
  || { tail -30 "$OUT/build.log" >&2; die "podman build of mapalign-prometheus:dev failed"; }
prom_s="$(since "$t0")"
image_mb="$(podman image inspect -f '{{.Size}}' localhost/mapalign:dev | awk '{ printf "%.0f", $1 / 1e6 }')"
prom_mb="$(podman image inspect -f '{{.Size}}' localhost/mapalign-prometheus:dev | awk '{ printf "%.0f", $1 / 1e6 }')"
echo "mapalign:dev $image_mb MB in $image_s s; mapalign-prometheus:dev $prom_mb MB in $prom_s s"
# Every library the binaries link is in the runtime stage.
if podman run --rm --entrypoint /bin/sh mapalign:dev -c 'ldd /usr/local/bin/mapalign*' 2>&1 \
    | grep 'not found'; then
  die "the image lacks libraries its binaries link (Dockerfile, runtime stage)"
fi
podman run --rm mapalign:dev --version

# 4. The topology, from fresh volumes (a cold start builds the map index into feature-cache).
say "docker-compose.yml with podman-compose (project $PROJECT)"
"${compose[@]}" down -v >/dev/null 2>&1 || true
t_demo="$(now)"
"${compose[@]}" up -d >"$OUT/compose-up.log" 2>&1 || { tail -30 "$OUT/compose-up.log" >&2; die "podman-compose up failed"; }
deadline=$(( $(date +%s) + DEMO_TIMEOUT ))
left() { echo $(( deadline - $(date +%s) )); }
server="${PROJECT}_server_1"
state() { podman inspect -f '{{.State.Status}}' "$1" 2>/dev/null || echo missing; }
exit_code() { podman inspect -f '{{.State.ExitCode}}' "$1" 2>/dev/null || echo 255; }

# 5. Kill the server once a snapshot of the fused map holds robot scans, while robots localise.
printf 'waiting for the server to fuse robot scans and save a snapshot'
until podman logs "$server" 2>&1 | grep -q 'fused snapshot saved'; do
  [ "$(left)" -gt 0 ] || { echo; podman logs --tail 20 "$server" >&2; die "no fused snapshot in time"; }
  if [ "$(state "${PROJECT}_simulate_1")" = exited ] && [ "$(exit_code "${PROJECT}_simulate_1")" != 0 ]; then
    echo; podman logs --tail 5 "${PROJECT}_simulate_1" >&2; die "the simulate service failed"
  fi
  running=0
  for r in 1 2 3; do [ "$(state "${PROJECT}_robot-${r}_1")" = running ] && running=1; done
  if [ "$running" = 0 ] && podman logs "$server" 2>&1 | grep -q 'state=READY'; then
    echo; die "the robots finished before the first fused snapshot: the kill would not be mid-session"
  fi
  printf '.'; sleep 1
done
echo
kill_at="$(since "$t_demo")"
say "killing the server container mid-session (SIGKILL) at ${kill_at} s, then starting it again"
podman kill -s KILL "$server" >/dev/null
podman wait "$server" >/dev/null 2>&1 || true
restart_t0="$(now)"
podman start "$server" >/dev/null
until podman exec "$server" mapalign-client --server 127.0.0.1:50051 health >/dev/null 2>&1; do
  [ "$(left)" -gt 0 ] || die "the restarted server is not SERVING in time"
  sleep 1
done
restart_s="$(since "$restart_t0")"
echo "SERVING again after $restart_s s"

# 6. The robots end; each prints what the native demo's robots print.
for r in 1 2 3; do
  c="${PROJECT}_robot-${r}_1"
  while [ "$(state "$c")" = running ] || [ "$(state "$c")" = created ]; do
    [ "$(left)" -gt 0 ] || { podman stop -t 2 "$c" >/dev/null 2>&1 || true; break; }
    sleep 1
  done
done
demo_s="$(since "$t_demo")"
failed=0
robots_right=0
for r in 1 2 3; do
  c="${PROJECT}_robot-${r}_1"
  say "robot-$r"
  podman logs "$c" 2>&1 | sed "s/^/[robot-$r] /"
  final="$(podman logs "$c" 2>&1 | grep '^final:' | tail -1 || true)"
  if [ "$(exit_code "$c")" = 0 ] && grep -q 'SUCCESS' <<<"$final"; then
    robots_right=$((robots_right + 1))
  else
    echo "robot-$r: did not end right (exit $(exit_code "$c"); ${final:-no final answer})" >&2
    failed=1
  fi
done

# 7. The restarted server: the index from the cache volume, the fused map from its snapshot.
say "server (after the restart)"
podman logs "$server" >"$OUT/server.log" 2>&1
grep -E 'state=READY|fused map ready|fused snapshot saved' "$OUT/server.log" | sed 's/^/[server] /'
from_cache=0; from_snapshot=0; snapshot_voxels=0
grep -q 'state=READY from_cache=true' "$OUT/server.log" && from_cache=1
line="$(grep 'fused map ready: from_snapshot=true' "$OUT/server.log" | tail -1 || true)"
if [ -n "$line" ]; then
  from_snapshot=1
  snapshot_voxels="$(sed -n 's/.*robot_voxels=\([0-9]*\).*/\1/p' <<<"$line")"
fi
[ "$from_cache" = 1 ] || { echo "the restarted server rebuilt its index (no from_cache=true)" >&2; failed=1; }
if [ "$from_snapshot" != 1 ] || [ "${snapshot_voxels:-0}" -le 0 ]; then
  echo "the restarted server did not start from a snapshot with robot voxels" >&2; failed=1
fi

# 8. The fused map and traversability, fetched by a client container on the compose network.
say "fused map"
# As root in the container: the image's user (uid 10001) cannot write the host's $OUT.
fetch=(podman run --rm --user 0 --net "${PROJECT}_default" -v "$OUT:/out" --entrypoint mapalign-client
       mapalign:dev --server server:50051)
"${fetch[@]}" octomap --map-id site --out /out/fused.bt || failed=1
"${fetch[@]}" traversability --map-id site --png /out/traversability.png --source-png /out/sources.png \
  || failed=1
ls -l "$OUT/fused.bt" "$OUT/traversability.png" 2>/dev/null || true

# 9. Prometheus scraped the server (its target is up).
say "prometheus"
prom_up=0
for _ in $(seq 60); do
  if /usr/bin/python3 - <<'EOF'
import json, sys, urllib.request
q = "http://127.0.0.1:9090/api/v1/query?query=up%7Bjob%3D%22mapalign%22%7D"
try:
    r = json.load(urllib.request.urlopen(q, timeout=3))
except Exception:
    sys.exit(1)
res = r.get("data", {}).get("result", [])
print("up{job=\"mapalign\"} =", [x["value"][1] for x in res])
sys.exit(0 if res and all(x["value"][1] == "1" for x in res) else 1)
EOF
  then prom_up=1; break; fi
  sleep 2
done
[ "$prom_up" = 1 ] || { echo "Prometheus did not scrape the server" >&2; failed=1; }

cat > "$RESULTS" <<EOF
{"image_build": "$IMAGE_BUILD", "base_image_s": $base_s, "image_build_s": $image_s,
 "image_mb": $image_mb, "prometheus_build_s": $prom_s, "prometheus_image_mb": $prom_mb,
 "demo_s": $demo_s, "kill_at_s": $kill_at, "restart_serving_s": $restart_s,
 "robots_right": $robots_right, "robots": 3, "index_from_cache": $from_cache,
 "fused_from_snapshot": $from_snapshot, "snapshot_robot_voxels": ${snapshot_voxels:-0},
 "prometheus_up": $prom_up, "ok": $([ "$failed" = 0 ] && echo true || echo false)}
EOF
say "done in $demo_s s (topology); robots right: $robots_right of 3; results: $RESULTS"
exit "$failed"
