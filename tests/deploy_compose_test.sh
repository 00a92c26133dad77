#!/usr/bin/env bash
# Validates docker-compose.yml with Debian's docker-compose (no Docker engine needed), and checks
# that the validator really validates (a broken copy must be refused) and that the topology is the
# one docs/deployment.md describes. Usage: deploy_compose_test.sh REPO_ROOT
# Exit 0 pass, 1 fail, 77 skipped (docker-compose missing outside CI; under CI=true that fails).
set -uo pipefail
root="${1:?usage: $0 REPO_ROOT}"
compose="$root/docker-compose.yml"
fail() { echo "FAIL: $*" >&2; exit 1; }

if ! command -v docker-compose >/dev/null 2>&1; then
  if [ "${CI:-}" = "true" ]; then
    fail "docker-compose is not installed (scripts/install-deps.sh installs it); CI must validate docker-compose.yml"
  fi
  echo "SKIP: docker-compose not installed (apt-get install docker-compose)"
  exit 77
fi
[ -f "$compose" ] || fail "$compose missing"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

# 1. The file itself: schema and interpolation (docker-compose config -q exits non-zero on errors).
( cd "$root" && docker-compose -f "$compose" config -q ) || fail "docker-compose config -q rejected docker-compose.yml"

# 2. The validator is not a no-op: the same file with one misspelt key must be refused.
sed 's/^    healthcheck:$/    healthchek:/' "$compose" > "$tmp/docker-compose.yml"
cmp -s "$compose" "$tmp/docker-compose.yml" && fail "could not make the broken copy (no healthcheck key?)"
if ( cd "$root" && docker-compose -f "$tmp/docker-compose.yml" config -q ) 2>"$tmp/err"; then
  fail "docker-compose accepted a misspelt key: validation is not effective"
fi
grep -q "healthchek" "$tmp/err" || fail "unexpected error for the broken copy: $(cat "$tmp/err")"

# 3. The topology: server with health check, metrics and a persistent cache; 2-3 robots running
#    Localize against it; Prometheus scraping the server's metrics port.
( cd "$root" && docker-compose -f "$compose" config ) > "$tmp/rendered.yml" || fail "config failed"
services="$( cd "$root" && docker-compose -f "$compose" config --services )"
for s in server prometheus; do
  grep -qx "$s" <<<"$services" || fail "service '$s' missing (have: $(echo $services))"
done
robots=$(grep -c '^robot-' <<<"$services")
[ "$robots" -ge 2 ] && [ "$robots" -le 3 ] || fail "expected 2-3 robot services, found $robots"
localize=$(grep -c 'localize --map-id' "$compose")
[ "$localize" -eq "$robots" ] || fail "every robot must replay a run through Localize ($localize of $robots)"
grep -q -- '--metrics 0.0.0.0:9464' "$compose" || fail "server does not expose metrics on 9464"
grep -q 'feature-cache:/var/cache/mapalign' "$compose" || fail "no persistent feature-cache volume"
grep -q -- '--cache-dir /var/cache/mapalign' "$compose" || fail "server does not use the cache volume"
grep -q 'mapalign-client.*health' "$tmp/rendered.yml" || \
  grep -A6 'healthcheck:' "$tmp/rendered.yml" | grep -q health || fail "server healthcheck missing"
prom="$root/deploy/prometheus/prometheus.yml"
[ -f "$prom" ] || fail "$prom missing (mounted by the prometheus service)"
grep -q '"server:9464"' "$prom" || fail "prometheus does not scrape server:9464"
grep -q 'deploy/prometheus/prometheus.yml:/etc/prometheus/prometheus.yml' "$compose" || \
  fail "prometheus config not mounted"
grep -q 'deploy/prometheus/rules.yml:/etc/prometheus/rules.yml' "$compose" || \
  fail "prometheus rules (deploy/prometheus/rules.yml, named in prometheus.yml) not mounted"
# promtool (Debian's prometheus package) checks the rules' syntax and PromQL when it is there.
if command -v promtool >/dev/null 2>&1; then
  promtool check rules "$root/deploy/prometheus/rules.yml" || fail "promtool rejects rules.yml"
fi
# Published ports stay on the host's loopback (the demo runs --insecure).
if grep -E '^\s+- "[0-9]+:[0-9]+"' "$compose"; then fail "a port is published on all interfaces"; fi
# The image the services use is built from this repository's Dockerfile, which has a health check.
grep -q '^HEALTHCHECK' "$root/Dockerfile" || fail "Dockerfile has no HEALTHCHECK"
grep -q '^USER ' "$root/Dockerfile" || fail "Dockerfile does not drop root"
echo "docker-compose.yml: valid, $robots robots, server + prometheus"
