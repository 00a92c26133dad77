// Renders a kustomization (the subset of kustomize that k8s/ uses; anything else is refused, not
// ignored) and validates every object against the Kubernetes OpenAPI schemas of the npm package
// kubernetes-models, then checks what the schemas cannot: references between objects, probes,
// resources against the measured memory, and exactly one fused-map writer per map.
//
//   node validate.mjs render DIR            prints the rendered objects as one JSON array
//   node validate.mjs check DIR [DIR...]    renders and validates; exit 1 on any problem
//   node validate.mjs check-json FILE       validates objects rendered elsewhere (kubectl kustomize)
//   node validate.mjs selftest DIR          broken variants of DIR's rendering must each be refused
import fs from "node:fs";
import path from "node:path";
import YAML from "yaml";

// ---------------------------------------------------------------------------------------------
// Rendering

const KNOWN_KEYS = new Set(["apiVersion", "kind", "resources", "namespace", "labels", "images",
                            "patches"]);
const CLUSTER_SCOPED = new Set(["Namespace", "PersistentVolume", "StorageClass", "ClusterRole",
                                "ClusterRoleBinding", "CustomResourceDefinition"]);

function readYamlDocs(file) {
  const docs = YAML.parseAllDocuments(fs.readFileSync(file, "utf8"));
  const out = [];
  for (const d of docs) {
    if (d.errors.length) throw new Error(`${file}: ${d.errors[0].message}`);
    const v = d.toJSON();
    if (v !== null && v !== undefined) out.push(v);
  }
  return out;
}

// RFC 6901 pointer into obj: [parent, key]; creates nothing.
function resolvePointer(obj, pointer, what) {
  if (!pointer.startsWith("/")) throw new Error(`${what}: path '${pointer}' must start with /`);
  const parts = pointer.slice(1).split("/").map((p) => p.replace(/~1/g, "/").replace(/~0/g, "~"));
  let cur = obj;
  for (let i = 0; i < parts.length - 1; i++) {
    const k = Array.isArray(cur) ? Number(parts[i]) : parts[i];
    if (cur === null || typeof cur !== "object" || !(k in cur)) {
      throw new Error(`${what}: path '${pointer}' does not exist`);
    }
    cur = cur[k];
  }
  const last = parts[parts.length - 1];
  return [cur, Array.isArray(cur) && last !== "-" ? Number(last) : last];
}

// JSON 6902 add / replace / remove (what kustomize's `patches` with a target applies).
function applyJson6902(obj, ops, what) {
  for (const op of ops) {
    const [parent, key] = resolvePointer(obj, op.path, what);
    if (op.op === "replace") {
      if (!(key in parent)) throw new Error(`${what}: replace of missing '${op.path}'`);
      parent[key] = op.value;
    } else if (op.op === "add") {
      if (Array.isArray(parent)) {
        if (key === "-") parent.push(op.value);
        else parent.splice(key, 0, op.value);
      } else {
        parent[key] = op.value;
      }
    } else if (op.op === "remove") {
      if (!(key in parent)) throw new Error(`${what}: remove of missing '${op.path}'`);
      if (Array.isArray(parent)) parent.splice(key, 1);
      else delete parent[key];
    } else {
      throw new Error(`${what}: unsupported op '${op.op}'`);
    }
  }
}

function podSpecs(o) {
  if (o.kind === "Pod") return [{ meta: o.metadata, spec: o.spec }];
  const t = o.spec?.template;
  if (t && ["Deployment", "StatefulSet", "DaemonSet", "ReplicaSet", "Job"].includes(o.kind)) {
    return [{ meta: (t.metadata ??= {}), spec: t.spec }];
  }
  return [];
}

export function render(dir) {
  const kfile = ["kustomization.yaml", "kustomization.yml", "Kustomization"]
    .map((f) => path.join(dir, f)).find((f) => fs.existsSync(f));
  if (!kfile) throw new Error(`${dir}: no kustomization.yaml`);
  const [k] = readYamlDocs(kfile);
  for (const key of Object.keys(k)) {
    if (!KNOWN_KEYS.has(key)) throw new Error(`${kfile}: '${key}' is not supported by this renderer`);
  }
  let objs = [];
  for (const r of k.resources ?? []) {
    const p = path.join(dir, r);
    if (fs.statSync(p).isDirectory()) objs.push(...render(p));
    else objs.push(...readYamlDocs(p));
  }
  for (const l of k.labels ?? []) {
    for (const o of objs) {
      Object.assign((o.metadata.labels ??= {}), l.pairs);
      if (l.includeTemplates || l.includeSelectors) {
        for (const ps of podSpecs(o)) Object.assign((ps.meta.labels ??= {}), l.pairs);
        // kustomize labels a StatefulSet's volumeClaimTemplates with its templates.
        for (const v of o.kind === "StatefulSet" ? o.spec.volumeClaimTemplates ?? [] : []) {
          Object.assign(((v.metadata ??= {}).labels ??= {}), l.pairs);
        }
      }
      if (l.includeSelectors) {
        if (o.spec?.selector?.matchLabels) Object.assign(o.spec.selector.matchLabels, l.pairs);
        else if (o.kind === "Service" && o.spec?.selector) Object.assign(o.spec.selector, l.pairs);
      }
    }
  }
  for (const img of k.images ?? []) {
    for (const o of objs) {
      for (const ps of podSpecs(o)) {
        for (const c of [...(ps.spec.containers ?? []), ...(ps.spec.initContainers ?? [])]) {
          const [name, tag] = c.image.split(":");
          if (name !== img.name) continue;
          c.image = `${img.newName ?? name}${img.newTag ? ":" + img.newTag : tag ? ":" + tag : ""}`;
        }
      }
    }
  }
  for (const p of k.patches ?? []) {
    if (!p.target || (!p.patch && !p.path)) throw new Error(`${kfile}: a patch needs target and patch`);
    const ops = YAML.parse(p.patch ?? fs.readFileSync(path.join(dir, p.path), "utf8"));
    if (!Array.isArray(ops)) throw new Error(`${kfile}: only JSON 6902 patches are supported`);
    const hits = objs.filter((o) => (!p.target.kind || o.kind === p.target.kind) &&
                                    (!p.target.name || o.metadata.name === p.target.name));
    if (hits.length === 0) throw new Error(`${kfile}: patch target ${JSON.stringify(p.target)} matches nothing`);
    for (const o of hits) applyJson6902(o, ops, `${kfile} patch on ${o.kind}/${o.metadata.name}`);
  }
  if (k.namespace) {
    for (const o of objs) {
      if (!CLUSTER_SCOPED.has(o.kind)) o.metadata.namespace = k.namespace;
    }
  }
  return objs;
}

// ---------------------------------------------------------------------------------------------
// Validation

async function modelClass(apiVersion, kind) {
  const [group, version] = apiVersion.includes("/") ? apiVersion.split("/") : [null, apiVersion];
  const mod = await import(group ? `kubernetes-models/${group}/${version}` : `kubernetes-models/${version}`);
  const cls = mod[kind];
  if (!cls) throw new Error(`no schema for ${apiVersion} ${kind}`);
  return cls;
}

function parseQuantity(q) {
  const m = /^([0-9.]+)(m|Ki|Mi|Gi|Ti|k|M|G)?$/.exec(String(q));
  if (!m) return NaN;
  const f = { m: 1e-3, Ki: 1024, Mi: 1024 ** 2, Gi: 1024 ** 3, Ti: 1024 ** 4, k: 1e3, M: 1e6, G: 1e9 };
  return Number(m[1]) * (m[2] ? f[m[2]] : 1);
}

const matches = (selector, labels) =>
  Object.entries(selector ?? {}).every(([k, v]) => (labels ?? {})[k] === v);

function parseLines(text) {
  return String(text ?? "").split("\n").map((l) => l.trim()).filter((l) => l && !l.startsWith("#"));
}

export async function validate(objs, where) {
  const problems = [];
  const bad = (msg) => problems.push(`${where}: ${msg}`);
  const seen = new Set();
  for (const o of objs) {
    const id = `${o.kind}/${o.metadata?.namespace ?? ""}/${o.metadata?.name}`;
    if (seen.has(id)) bad(`duplicate ${id}`);
    seen.add(id);
    try {
      const Cls = await modelClass(o.apiVersion, o.kind);
      new Cls(o).validate();
    } catch (e) {
      bad(`${o.kind}/${o.metadata?.name}: schema: ${e.message}`);
    }
  }
  const byKind = (k) => objs.filter((o) => o.kind === k);
  const find = (k, n) => objs.find((o) => o.kind === k && o.metadata.name === n);
  const workloads = [...byKind("StatefulSet"), ...byKind("Deployment")];
  if (workloads.length === 0) bad("no StatefulSet or Deployment");
  for (const kind of ["Service", "ConfigMap", "PersistentVolumeClaim", "HorizontalPodAutoscaler",
                      "PodDisruptionBudget"]) {
    if (byKind(kind).length === 0) bad(`no ${kind}`);
  }
  for (const w of workloads) {
    const name = `${w.kind}/${w.metadata.name}`;
    const tpl = w.spec.template;
    const podLabels = tpl.metadata?.labels ?? {};
    if (!matches(w.spec.selector?.matchLabels, podLabels)) bad(`${name}: selector does not match its pods`);
    if (w.kind === "StatefulSet") {
      const svc = find("Service", w.spec.serviceName);
      if (!svc) bad(`${name}: serviceName ${w.spec.serviceName} is not a Service here`);
      else if (svc.spec.clusterIP !== "None") bad(`${name}: serviceName must be a headless Service`);
    }
    const claimTemplates = new Set((w.spec.volumeClaimTemplates ?? []).map((v) => v.metadata.name));
    const volumes = new Map((tpl.spec.volumes ?? []).map((v) => [v.name, v]));
    for (const v of volumes.values()) {
      if (v.configMap && !find("ConfigMap", v.configMap.name)) bad(`${name}: ConfigMap ${v.configMap.name} missing`);
      if (v.persistentVolumeClaim && !find("PersistentVolumeClaim", v.persistentVolumeClaim.claimName)) {
        bad(`${name}: PVC ${v.persistentVolumeClaim.claimName} missing`);
      }
    }
    for (const c of tpl.spec.containers) {
      const cname = `${name} container ${c.name}`;
      const ports = new Map((c.ports ?? []).map((p) => [p.name, p.containerPort]));
      const portNumbers = new Set(ports.values());
      for (const m of c.volumeMounts ?? []) {
        if (!volumes.has(m.name) && !claimTemplates.has(m.name)) bad(`${cname}: mount of unknown volume ${m.name}`);
      }
      for (const probe of ["livenessProbe", "readinessProbe", "startupProbe"]) {
        const p = c[probe];
        if (!p) { bad(`${cname}: no ${probe}`); continue; }
        if (!p.grpc) { bad(`${cname}: ${probe} is not a native gRPC probe`); continue; }
        if (!portNumbers.has(p.grpc.port)) bad(`${cname}: ${probe} port ${p.grpc.port} is not a container port`);
      }
      const args = c.args ?? [];
      const flag = (f) => args.find((a) => a.startsWith(`--${f}=`))?.split("=").slice(1).join("=");
      const healthListen = flag("health-listen");
      if (healthListen && c.livenessProbe?.grpc && Number(healthListen.split(":").pop()) !== c.livenessProbe.grpc.port) {
        bad(`${cname}: probes do not target --health-listen ${healthListen}`);
      }
      if (flag("tls-cert") && !healthListen) bad(`${cname}: TLS on the main port needs --health-listen for the kubelet's gRPC probes`);
      const listen = flag("listen");
      if (!listen || Number(listen.split(":").pop()) !== ports.get("grpc")) bad(`${cname}: --listen does not match port 'grpc'`);
      const metrics = flag("metrics");
      if (!metrics || Number(metrics.split(":").pop()) !== ports.get("metrics")) bad(`${cname}: --metrics does not match port 'metrics'`);
      const r = c.resources ?? {};
      for (const res of ["cpu", "memory"]) {
        const req = parseQuantity(r.requests?.[res]), lim = parseQuantity(r.limits?.[res]);
        if (!(req > 0) || !(lim > 0)) { bad(`${cname}: ${res} request and limit are required`); continue; }
        if (req > lim) bad(`${cname}: ${res} request above its limit`);
      }
      // Single writer per map: every map has exactly one owner ordinal, below the HPA's floor.
      const env = new Map((c.env ?? []).map((e) => [e.name, e.value]));
      const fusionFile = env.get("MAPALIGN_FUSION_FILE"), mapsFile = env.get("MAPALIGN_MAPS_FILE");
      if (!fusionFile || !mapsFile) { bad(`${cname}: MAPALIGN_MAPS_FILE and MAPALIGN_FUSION_FILE are required`); continue; }
      const mount = (c.volumeMounts ?? []).find((m) => fusionFile.startsWith(m.mountPath + "/"));
      const cmVol = mount && volumes.get(mount.name)?.configMap;
      if (!cmVol || !mapsFile.startsWith(mount.mountPath + "/")) { bad(`${cname}: the maps/fusion files are not on a ConfigMap volume`); continue; }
      const cm = find("ConfigMap", cmVol.name);
      if (!cm) continue;
      const mapsKey = mapsFile.slice(mount.mountPath.length + 1), fusionKey = fusionFile.slice(mount.mountPath.length + 1);
      if (!(mapsKey in (cm.data ?? {})) || !(fusionKey in (cm.data ?? {}))) { bad(`ConfigMap ${cm.metadata.name}: keys ${mapsKey}, ${fusionKey} required`); continue; }
      const mapIds = parseLines(cm.data[mapsKey]).map((l) => {
        const m = /^(?:(\d+)\s+)?([A-Za-z0-9._-]{1,64})=(\/\S+)$/.exec(l);
        if (!m) bad(`ConfigMap ${cm.metadata.name}/${mapsKey}: bad line '${l}'`);
        return m ? m[2] : null;
      }).filter(Boolean);
      if (new Set(mapIds).size !== mapIds.length) bad(`ConfigMap ${cm.metadata.name}/${mapsKey}: a map id twice`);
      const owners = new Map();
      for (const l of parseLines(cm.data[fusionKey])) {
        const m = /^([A-Za-z0-9._-]{1,64})\s+(\d+)$/.exec(l);
        if (!m) { bad(`ConfigMap ${cm.metadata.name}/${fusionKey}: bad line '${l}'`); continue; }
        if (owners.has(m[1])) bad(`map ${m[1]} has two fused-map writers (ordinals ${owners.get(m[1])} and ${m[2]})`);
        owners.set(m[1], Number(m[2]));
      }
      // Memory: the request covers the measured peak RSS of one map times the maps every pod loads.
      const perMap = Number(tpl.metadata?.annotations?.["mapalign.io/measured-peak-rss-mib-per-map"]);
      if (!(perMap > 0)) bad(`${name}: annotation mapalign.io/measured-peak-rss-mib-per-map missing`);
      else if (parseQuantity(r.requests?.memory) < perMap * Math.max(1, mapIds.length) * 1024 ** 2) {
        bad(`${cname}: memory request below ${mapIds.length} maps x the measured ${perMap} MiB peak`);
      }
      for (const id of mapIds) if (!owners.has(id)) bad(`map ${id} has no fused-map owner`);
      for (const id of owners.keys()) if (!mapIds.includes(id)) bad(`fusion owner for unknown map ${id}`);
      const hpa = byKind("HorizontalPodAutoscaler").find((h) => h.spec.scaleTargetRef.name === w.metadata.name &&
                                                                h.spec.scaleTargetRef.kind === w.kind);
      const floor = hpa ? hpa.spec.minReplicas ?? 1 : w.spec.replicas ?? 1;
      for (const [id, ord] of owners) {
        if (ord >= floor) bad(`map ${id}: owner ordinal ${ord} can be scaled away (minimum ${floor} replicas)`);
      }
      if (w.kind !== "StatefulSet" && owners.size > 0 && floor > 1) bad(`${name}: ownership by ordinal needs a StatefulSet`);
    }
  }
  for (const s of byKind("Service")) {
    const pods = workloads.filter((w) => matches(s.spec.selector, w.spec.template.metadata?.labels));
    if (pods.length === 0) { bad(`Service ${s.metadata.name}: selector matches no pods`); continue; }
    for (const p of s.spec.ports) {
      if (typeof p.targetPort === "string" &&
          !pods.some((w) => w.spec.template.spec.containers.some((c) => (c.ports ?? []).some((cp) => cp.name === p.targetPort)))) {
        bad(`Service ${s.metadata.name}: targetPort ${p.targetPort} is no container port`);
      }
    }
  }
  for (const h of byKind("HorizontalPodAutoscaler")) {
    const t = h.spec.scaleTargetRef;
    const w = find(t.kind, t.name);
    if (!w) { bad(`HPA ${h.metadata.name}: target ${t.kind}/${t.name} missing`); continue; }
    if (!(h.spec.metrics ?? []).some((m) => m.type === "Resource" && m.resource?.name === "cpu")) bad(`HPA ${h.metadata.name}: no CPU metric`);
    if ((h.spec.minReplicas ?? 1) > h.spec.maxReplicas) bad(`HPA ${h.metadata.name}: minReplicas above maxReplicas`);
    if ((w.spec.replicas ?? 1) < (h.spec.minReplicas ?? 1) || (w.spec.replicas ?? 1) > h.spec.maxReplicas) {
      bad(`HPA ${h.metadata.name}: ${t.kind} replicas ${w.spec.replicas} outside [${h.spec.minReplicas}, ${h.spec.maxReplicas}]`);
    }
  }
  for (const p of byKind("PodDisruptionBudget")) {
    if (!workloads.some((w) => matches(p.spec.selector?.matchLabels, w.spec.template.metadata?.labels))) {
      bad(`PDB ${p.metadata.name}: selector matches no pods`);
    }
  }
  const namespaces = new Set(objs.filter((o) => !CLUSTER_SCOPED.has(o.kind)).map((o) => o.metadata.namespace ?? ""));
  if (namespaces.size > 1) bad(`objects in several namespaces: ${[...namespaces].join(", ")}`);
  return problems;
}

// ---------------------------------------------------------------------------------------------
// Self-test: each broken variant must be refused, or the checks above prove nothing.

const clone = (x) => JSON.parse(JSON.stringify(x));
const BREAKS = [
  ["replicas as a string (schema)", (o) => { sts(o).spec.replicas = "two"; }],
  ["a container without a name (schema)", (o) => { delete sts(o).spec.template.spec.containers[0].name; }],
  ["a gRPC probe without a port (schema)", (o) => { delete sts(o).spec.template.spec.containers[0].livenessProbe.grpc.port; }],
  ["an HPA without maxReplicas (schema)", (o) => { delete o.find((x) => x.kind === "HorizontalPodAutoscaler").spec.maxReplicas; }],
  ["an HTTP liveness probe", (o) => { sts(o).spec.template.spec.containers[0].livenessProbe = { httpGet: { path: "/", port: 9464 } }; }],
  ["a probe on an undeclared port", (o) => { sts(o).spec.template.spec.containers[0].readinessProbe.grpc.port = 1234; }],
  ["no memory limit", (o) => { delete sts(o).spec.template.spec.containers[0].resources.limits.memory; }],
  ["memory request below the measured peak", (o) => { sts(o).spec.template.spec.containers[0].resources.requests.memory = "64Mi"; }],
  ["two writers for one map", (o) => { const cm = o.find((x) => x.kind === "ConfigMap"); const first = parseLines(cm.data["fusion-owners"])[0].split(/\s+/)[0]; cm.data["fusion-owners"] += `${first} 1\n`; }],
  ["an owner the HPA can scale away", (o) => { o.find((x) => x.kind === "HorizontalPodAutoscaler").spec.minReplicas = 1; sts(o).spec.replicas = 1; }],
  ["a Service selecting no pods", (o) => { o.find((x) => x.kind === "Service").spec.selector = { app: "nothing" }; }],
  ["a mount of a missing ConfigMap", (o) => { o.splice(o.findIndex((x) => x.kind === "ConfigMap"), 1); }],
];
function sts(objs) { return objs.find((x) => x.kind === "StatefulSet"); }

async function selftest(dir) {
  const base = render(dir);
  const clean = await validate(base, dir);
  if (clean.length) { console.error(clean.join("\n")); return false; }
  let ok = true;
  for (const [what, breakIt] of BREAKS) {
    const objs = clone(base);
    breakIt(objs);
    const problems = await validate(objs, `${dir} (${what})`);
    if (problems.length === 0) { console.error(`selftest: '${what}' was accepted`); ok = false; }
    else console.log(`selftest: refused ${what}: ${problems[0]}`);
  }
  return ok;
}

async function main() {
  const [cmd, ...args] = process.argv.slice(2);
  if (cmd === "render") {
    console.log(JSON.stringify(render(args[0]), null, 1));
    return 0;
  }
  if (cmd === "check" || cmd === "check-json") {
    let failed = false;
    for (const a of args) {
      const objs = cmd === "check" ? render(a) : JSON.parse(fs.readFileSync(a, "utf8"));
      const problems = await validate(objs, a);
      if (problems.length) { console.error(problems.join("\n")); failed = true; }
      else console.log(`${a}: ${objs.length} objects valid (${[...new Set(objs.map((o) => o.kind))].join(", ")})`);
    }
    return failed ? 1 : 0;
  }
  if (cmd === "selftest") return (await selftest(args[0])) ? 0 : 1;
  console.error("usage: validate.mjs render|check|check-json|selftest ...");
  return 2;
}

main().then((rc) => process.exit(rc), (e) => { console.error(`validate.mjs: ${e.message}`); process.exit(1); });
