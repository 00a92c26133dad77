#!/usr/bin/env bash
# Installs the Debian 12 packages mapalign needs to build and test (run as root).
set -euo pipefail
PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config git
  lld  # faster links (CMakeLists.txt, MAPALIGN_USE_LLD)
  libpcl-dev libeigen3-dev libflann-dev liboctomap-dev libabsl-dev
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libpng-dev  # core/fusion PNG renders
  libgtest-dev libgmock-dev libbenchmark-dev prometheus-cpp-dev
  nlohmann-json3-dev libspdlog-dev
  libcli11-dev  # command-line parsing (server/options.cc, client/load)
  libssl-dev  # net/tls.cc (PEM checks), server/auth.cc (SHA-256, CRYPTO_memcmp)
)
# docker-compose validates docker-compose.yml without an engine (tests/deploy_compose_test.sh).
# MAPALIGN_DEPS=build (the Dockerfile's build stage) leaves out what only the tests use.
if [ "${MAPALIGN_DEPS:-all}" != build ]; then PACKAGES+=(docker-compose); fi
# scripts/plot_eval.py (evaluation plots); not needed to build.
if [ "${MAPALIGN_DEPS:-all}" != build ]; then PACKAGES+=(python3-matplotlib); fi
# scripts/container_demo.sh (tests/container_demo_test.sh): OCI images without a Docker engine.
# dnsname (with dnsmasq) resolves compose service names on podman's CNI networks; runc because
# crun refuses hybrid cgroups; debootstrap makes the debian:12 base image when no registry is
# reachable.
CONTAINER_PACKAGES=(podman podman-compose runc debootstrap
                    golang-github-containernetworking-plugin-dnsname dnsmasq-base)
if [ "${MAPALIGN_DEPS:-all}" != build ]; then PACKAGES+=("${CONTAINER_PACKAGES[@]}"); fi
# Tests only: openssl makes the TLS test certificates; clang + compiler-rt (libFuzzer, ASan, UBSan)
# and llvm (llvm-symbolizer) build and run scripts/fuzz.sh; clang-format checks the sources
# (scripts/format.sh).
if [ "${MAPALIGN_DEPS:-all}" != build ]; then
  PACKAGES+=(openssl clang libclang-rt-14-dev llvm clang-format)
  # clang's OpenMP runtime (omp.h and libomp.so), which clang's -fopenmp needs in the clang builds
  # (scripts/sanitize.sh, scripts/fuzz.sh, scripts/tsan.sh).
  PACKAGES+=(libomp-dev)
  # The Python client's tests (python/, tests/python_client_test.sh).
  PACKAGES+=(python3-grpcio python3-protobuf python3-numpy python3-pytest)
fi
# MAPALIGN_DEPS=bench: everything above plus Open3D for the peer benchmark (docs/benchmarks.md).
if [ "${MAPALIGN_DEPS:-all}" = bench ]; then PACKAGES+=(libopen3d-dev); fi
# MAPALIGN_DEPS=container (scripts/container_demo.sh): the container tools alone.
if [ "${MAPALIGN_DEPS:-all}" = container ]; then PACKAGES=("${CONTAINER_PACKAGES[@]}"); fi
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
