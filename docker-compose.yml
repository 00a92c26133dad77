# mapalign on a field laptop: one ground-station server, three simulated robots replaying UGV runs
# through Localize, and Prometheus scraping the server. Same topology natively on loopback:
# scripts/demo_stack.sh. Validated in CI with `docker-compose config -q` (tests/deploy_compose_test.sh).
#
#   docker-compose up --build            # first start builds the image and the map index (~1 min)
#   docker-compose logs -f robot-1       # a robot's T_map_odom hypotheses as they arrive
#   open http://127.0.0.1:9090           # Prometheus (mapalign_requests_total, ...)
#
# A mounted UAV map instead of the simulated one: put it in ./maps (read-only) and set
# MAPALIGN_MAP=/maps/uav.ply, e.g. `MAPALIGN_MAP=/maps/uav.ply docker-compose up`.
#
# A robot whose session ends with an error (the server restarted, say) waits for the server's
# health and starts a new session, up to 3 times.
#
# Plaintext without tokens (--insecure) is for this single-host demo: the gRPC port is published on
# the host's loopback only. Anything reachable from a network uses --tls-cert/--tls-key/--tokens.
version: "3.8"

x-mapalign-image: &image
  image: mapalign:dev
  build:
    context: .
    dockerfile: Dockerfile

services:
  # Simulates the site once into the `site` volume: one seed, so one UAV map (map.pcd, the same in
  # every run folder), and three UGV runs starting 0, 45 and 90 m along the site's path (40 scans,
  # 0.8 m apart, must fit in its 142 m).
  simulate:
    <<: *image
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        set -e
        for r in 1 2 3; do
          if [ ! -f /site/run-$$r/manifest.json ]; then
            mapalign simulate --scene outdoor --seed 1 --scans 40 --drift 0.01,0.2 \
              --start $$(( (r - 1) * 45 )) --out /site/run-$$r.tmp
            mv /site/run-$$r.tmp /site/run-$$r
          fi
        done
    volumes:
      - site:/site
    restart: "no"

  server:
    <<: *image
    depends_on:
      - simulate
    command:
      - /bin/sh
      - -c
      - |
        while [ ! -f /site/run-3/manifest.json ]; do sleep 2; done
        exec mapalign-entrypoint --insecure --listen 0.0.0.0:50051 --metrics 0.0.0.0:9464 \
          --cache-dir /var/cache/mapalign --fusion-snapshot-interval 10 --workers 2 --max-queue 8 \
          --map site=$${MAPALIGN_MAP:-/site/run-1/map.pcd}
    entrypoint: []
    environment:
      MAPALIGN_MAP: ${MAPALIGN_MAP:-/site/run-1/map.pcd}
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:9464:9464"
    volumes:
      - site:/site:ro
      - ./maps:/maps:ro
      - feature-cache:/var/cache/mapalign
    healthcheck:
      test: ["CMD", "mapalign-client", "--server", "127.0.0.1:50051", "health"]
      interval: 15s
      timeout: 6s
      retries: 3
      start_period: 300s
    stop_grace_period: 15s
    restart: unless-stopped

  robot-1:
    <<: *image
    depends_on:
      - server
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        for attempt in 1 2 3; do
          until mapalign-client --server server:50051 health >/dev/null 2>&1; do sleep 3; done
          mapalign-client --server server:50051 localize --map-id site \
            --run /site/run-1/manifest.json --max-scans 40 && exit 0
          echo "robot-1: session $$attempt ended with an error: starting a new one" >&2
        done
        exit 1
    volumes:
      - site:/site:ro
    restart: "no"

  robot-2:
    <<: *image
    depends_on:
      - server
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        for attempt in 1 2 3; do
          until mapalign-client --server server:50051 health >/dev/null 2>&1; do sleep 3; done
          mapalign-client --server server:50051 localize --map-id site \
            --run /site/run-2/manifest.json --max-scans 40 && exit 0
          echo "robot-2: session $$attempt ended with an error: starting a new one" >&2
        done
        exit 1
    volumes:
      - site:/site:ro
    restart: "no"

  robot-3:
    <<: *image
    depends_on:
      - server
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        for attempt in 1 2 3; do
          until mapalign-client --server server:50051 health >/dev/null 2>&1; do sleep 3; done
          mapalign-client --server server:50051 localize --map-id site \
            --run /site/run-3/manifest.json --max-scans 40 && exit 0
          echo "robot-3: session $$attempt ended with an error: starting a new one" >&2
        done
        exit 1
    volumes:
      - site:/site:ro
    restart: "no"

  # Debian's Prometheus package in a Debian image (deploy/prometheus/Dockerfile): no registry
  # beyond Debian's is needed.
  prometheus:
    image: mapalign-prometheus:dev
    build:
      context: deploy/prometheus
    depends_on:
      - server
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.path=/prometheus
      - --storage.tsdb.retention.time=7d
    ports:
      - "127.0.0.1:9090:9090"
    volumes:
      - ./deploy/prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./deploy/prometheus/rules.yml:/etc/prometheus/rules.yml:ro
      - prometheus-data:/prometheus
    restart: unless-stopped

volumes:
  site: {}
  feature-cache: {}
  prometheus-data: {}
