#!/usr/bin/env bash
# Validates k8s/ (the base and every overlay) with a real schema validator: the npm package
# kubernetes-models (Kubernetes OpenAPI schemas), installed at pinned versions under the build tree,
# plus the cross-object and single-fused-map-writer checks of tests/deploy_k8s/validate.mjs; and
# proves the checks can fail (selftest: broken variants must be refused). When kubectl is on PATH,
# its own kustomize rendering is validated too and must equal ours.
# Usage: deploy_k8s_test.sh REPO_ROOT WORK_DIR. Exit 0 pass, 1 fail, 77 skipped (no node/npm or no
# npm registry outside CI; under CI=true those fail).
set -uo pipefail
root="${1:?usage: $0 REPO_ROOT WORK_DIR}"
work="${2:?usage: $0 REPO_ROOT WORK_DIR}"
fail() { echo "FAIL: $*" >&2; exit 1; }
skip() {
  if [ "${CI:-}" = "true" ]; then fail "$* (CI must validate k8s/)"; fi
  echo "SKIP: $*"; exit 77
}
command -v node >/dev/null 2>&1 || skip "node is not installed"
command -v npm >/dev/null 2>&1 || skip "npm is not installed"

# Install (once per build tree; again when the pinned versions change).
mkdir -p "$work"
if ! cmp -s "$root/tests/deploy_k8s/package.json" "$work/package.json" || [ ! -d "$work/node_modules/kubernetes-models" ]; then
  cp "$root/tests/deploy_k8s/package.json" "$work/package.json"
  rm -rf "$work/node_modules"
  ( cd "$work" && npm install --no-audit --no-fund --ignore-scripts --no-package-lock --loglevel=error ) \
    >"$work/npm.log" 2>&1 || { cat "$work/npm.log" >&2; skip "npm install of kubernetes-models failed"; }
fi
cp "$root/tests/deploy_k8s/validate.mjs" "$work/validate.mjs"
v() { ( cd "$work" && node validate.mjs "$@" ); }

dirs=("$root/k8s/base")
for o in "$root"/k8s/overlays/*/; do dirs+=("${o%/}"); done
[ ${#dirs[@]} -ge 2 ] || fail "expected k8s/base and at least one overlay"
v check "${dirs[@]}" || fail "k8s manifests are invalid"
for d in "${dirs[@]}"; do
  v selftest "$d" >"$work/selftest.log" 2>&1 || { cat "$work/selftest.log" >&2; fail "selftest on $d: a broken variant was accepted"; }
  echo "$d: $(grep -c '^selftest: refused' "$work/selftest.log") broken variants refused"
done

if command -v kubectl >/dev/null 2>&1; then
  for d in "${dirs[@]}"; do
    name="$(basename "$d")"
    kubectl kustomize "$d" >"$work/$name.kubectl.yaml" 2>"$work/kubectl.err" || { cat "$work/kubectl.err" >&2; fail "kubectl kustomize $d failed"; }
    ( cd "$work" && node --input-type=module -e '
        import fs from "node:fs"; import YAML from "yaml";
        const docs = YAML.parseAllDocuments(fs.readFileSync(process.argv[1], "utf8")).map((d) => d.toJSON()).filter(Boolean);
        fs.writeFileSync(process.argv[2], JSON.stringify(docs));' "$work/$name.kubectl.yaml" "$work/$name.kubectl.json" ) \
      || fail "cannot read kubectl's rendering of $d"
    v check-json "$work/$name.kubectl.json" || fail "kubectl's rendering of $d is invalid"
    v render "$d" >"$work/$name.ours.json" || fail "render $d"
    ( cd "$work" && node --input-type=module -e '
        import fs from "node:fs";
        // kustomize drops the final newline of the last block scalar in a patch (the entrypoint
        // reads a last line with or without one), so ConfigMap values compare without it.
        const norm = (x) => Array.isArray(x) ? x.map(norm) : x && typeof x === "object"
          ? Object.fromEntries(Object.keys(x).sort().map((k) => [k, norm(x[k])])) : x;
        const trim = (o) => { if (o.kind === "ConfigMap") for (const k in o.data ?? {}) o.data[k] = String(o.data[k]).replace(/\n$/, ""); return o; };
        const key = (o) => `${o.kind}/${o.metadata.namespace ?? ""}/${o.metadata.name}`;
        const load = (f) => new Map(JSON.parse(fs.readFileSync(f, "utf8")).map((o) => [key(o), JSON.stringify(norm(trim(o)))]));
        const a = load(process.argv[1]), b = load(process.argv[2]);
        const diff = [...new Set([...a.keys(), ...b.keys()])].filter((k) => a.get(k) !== b.get(k));
        if (diff.length) { console.error("renderings differ: " + diff.join(", ")); process.exit(1); }' \
        "$work/$name.ours.json" "$work/$name.kubectl.json" ) || fail "our rendering of $d differs from kubectl kustomize"
    echo "$d: kubectl kustomize renders the same objects"
  done
else
  echo "kubectl not on PATH: cross-check with kubectl kustomize skipped (the schema checks ran)"
fi
