# mapalign ground station: multi-stage image on Debian 12.
#   docker build -t mapalign:dev .
#   docker run --rm -p 127.0.0.1:50051:50051 mapalign:dev --insecure --map site=/maps/uav.ply
# Stage 1 builds with the project's own package list (scripts/install-deps.sh); stage 2 carries
# only the binaries and the runtime libraries they link (found with ldd + dpkg -S, see
# docs/deployment.md), runs as an unprivileged user and checks health over grpc.health.v1.

# ---- build ---------------------------------------------------------------------------------
FROM debian:12 AS build
ENV DEBIAN_FRONTEND=noninteractive
# MAPALIGN_PREBUILT: a folder of the build context holding the four binaries, already built on
# Debian 12 from the same packages (scripts/container_demo.sh with IMAGE_BUILD=prebuilt, as CI
# does, to skip a second compile). Empty (the default): compile here.
ARG MAPALIGN_PREBUILT=
WORKDIR /src
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN if [ -z "$MAPALIGN_PREBUILT" ]; then \
      MAPALIGN_DEPS=build bash scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*; \
    fi
# Only what the build reads, so that a change to docs, tests or compose files reuses the compiled
# layer. deploy/ holds the entrypoint (and deploy/prebuilt when given).
COPY CMakeLists.txt ./
COPY cmake/ cmake/
COPY core/ core/
COPY proto/ proto/
COPY server/ server/
COPY client/ client/
COPY tools/ tools/
COPY deploy/ deploy/
# The git commit the binaries report (--version, mapalign_build_info): the build context has no .git.
ARG MAPALIGN_COMMIT=unknown
# Tests and benchmarks are not part of the image; the build is the same Release build as CI's.
RUN install -d /out/bin \
 && if [ -n "$MAPALIGN_PREBUILT" ]; then \
      install -m 0755 "$MAPALIGN_PREBUILT/mapalign-server" "$MAPALIGN_PREBUILT/mapalign-client" \
        "$MAPALIGN_PREBUILT/mapalign-load" "$MAPALIGN_PREBUILT/mapalign" /out/bin/; \
    else \
      cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
        -DMAPALIGN_BUILD_TESTS=OFF -DMAPALIGN_BUILD_BENCHMARKS=OFF \
        -DMAPALIGN_COMMIT="$MAPALIGN_COMMIT" \
      && cmake --build /build -j "$(nproc)" \
        --target mapalign-server mapalign-client mapalign-load mapalign \
      && install -m 0755 /build/server/mapalign-server /build/client/mapalign-client \
        /build/client/mapalign-load /build/tools/mapalign /out/bin/; \
    fi \
 && install -m 0755 deploy/entrypoint.sh /out/bin/mapalign-entrypoint

# ---- runtime -------------------------------------------------------------------------------
FROM debian:12-slim AS runtime
ENV DEBIAN_FRONTEND=noninteractive
# Runtime libraries only (no -dev packages, no compiler): what the four binaries link.
RUN apt-get update -q \
 && apt-get install -y -q --no-install-recommends \
      libpcl-common1.13 libpcl-io1.13 libpcl-features1.13 libpcl-filters1.13 \
      libpcl-kdtree1.13 libpcl-keypoints1.13 libpcl-ml1.13 libpcl-octree1.13 \
      libpcl-registration1.13 libpcl-sample-consensus1.13 libpcl-search1.13 \
      libpcl-segmentation1.13 libflann1.9 liboctomap1.9 \
      libgrpc++1.51 libgrpc29 libprotobuf32 libabsl20220623 \
      libprometheus-cpp-core1.0 libprometheus-cpp-pull1.0 libspdlog1.10 libfmt9 \
      libboost-filesystem1.74.0 libboost-iostreams1.74.0 libgomp1 libtbb12 libssl3 libpng16-16 \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 mapalign \
 && useradd --system --uid 10001 --gid mapalign --home-dir /var/lib/mapalign \
      --shell /usr/sbin/nologin mapalign \
 && install -d -o mapalign -g mapalign /var/lib/mapalign /var/cache/mapalign /maps /site
COPY --from=build /out/bin/ /usr/local/bin/
USER 10001:10001
WORKDIR /var/lib/mapalign
# 50051 gRPC (Align, Localize, maps, fused maps, health); 9464 Prometheus /metrics.
EXPOSE 50051 9464
VOLUME ["/var/cache/mapalign"]
# grpc.health.v1 Check through the project's own client: exit 0 only when SERVING (i.e. every
# --map map is READY). A cold start builds the map index: give it time before failures count.
# MAPALIGN_HEALTH_ADDR: where to ask; with TLS on the main port, the plaintext --health-listen one.
ENV MAPALIGN_HEALTH_ADDR=127.0.0.1:50051
HEALTHCHECK --interval=15s --timeout=6s --start-period=300s --retries=3 \
  CMD mapalign-client --server "$MAPALIGN_HEALTH_ADDR" health || exit 1
ENTRYPOINT ["mapalign-entrypoint"]
CMD ["--listen", "0.0.0.0:50051", "--metrics", "0.0.0.0:9464", "--cache-dir", "/var/cache/mapalign"]
