#!/usr/bin/python3
"""Checks the deployment manifests of deploy/ against each other and against the image.

deploy/k8s/*.yaml (the kustomization's resources), deploy/k8s/nginx.conf, deploy/Dockerfile and
deploy/compose.yaml are parsed (Debian python3-yaml) and cross-checked: required fields, the probes
on the gRPC port, the data dir on the data volume, the grace periods, the admin key secret, the
selectors, the proxy's upstreams. Each check is also run against mutated copies of the manifests,
which it must reject, so the test cannot pass vacuously.

  /usr/bin/python3 tests/deploy/k8s_manifests_test.py [REPO_ROOT]
"""
import copy
import os
import re
import sys

import yaml


def load(root):
    k8s = os.path.join(root, "deploy", "k8s")
    with open(os.path.join(k8s, "kustomization.yaml")) as f:
        kust = yaml.safe_load(f)
    docs = []
    for res in kust["resources"]:
        with open(os.path.join(k8s, res)) as f:
            docs += [d for d in yaml.safe_load_all(f) if d]
    gen = {}
    for g in kust.get("configMapGenerator", []):
        for fname in g["files"]:
            with open(os.path.join(k8s, fname)) as f:
                gen.setdefault(g["name"], {})[os.path.basename(fname)] = f.read()
    with open(os.path.join(root, "deploy", "Dockerfile")) as f:
        dockerfile = f.read()
    with open(os.path.join(root, "deploy", "compose.yaml")) as f:
        compose = yaml.safe_load(f)
    return {"docs": docs, "generated": gen, "dockerfile": dockerfile, "compose": compose}


def one(docs, kind, name=None):
    found = [d for d in docs if d.get("kind") == kind and (name is None or d["metadata"]["name"] == name)]
    if len(found) != 1:
        raise AssertionError(f"expected one {kind}{' ' + name if name else ''}, found {len(found)}")
    return found[0]


def port_of(hostport, what):
    m = re.fullmatch(r"(\[[^\]]+\]|[^:]+):(\d+)", hostport or "")
    if not m:
        raise AssertionError(f"{what} '{hostport}' is not HOST:PORT")
    return int(m.group(2))


def labels_match(selector, labels):
    return all(labels.get(k) == v for k, v in selector.items())


def dockerfile_final_stage(text):
    # Lines of the last stage, with backslash continuations joined.
    joined = re.sub(r"\\\n\s*", " ", text)
    stages = re.split(r"(?m)^FROM ", joined)
    return stages[-1].splitlines()


def check(m):
    """Returns the list of problems (empty = the manifests are consistent)."""
    errors = []

    def need(cond, msg):
        if not cond:
            errors.append(msg)

    docs = m["docs"]
    try:
        sts = one(docs, "StatefulSet")
        cm = one(docs, "ConfigMap", "locd-config")
    except AssertionError as e:
        return [str(e)]
    env = dict(cm["data"])
    spec = sts["spec"]
    pod = spec["template"]["spec"]
    pod_labels = spec["template"]["metadata"]["labels"]
    need(labels_match(spec["selector"]["matchLabels"], pod_labels), "StatefulSet selector does not match its pod labels")
    need(spec.get("serviceName") and any(d["kind"] == "Service" and d["metadata"]["name"] == spec["serviceName"]
                                         and d["spec"].get("clusterIP") == "None" for d in docs),
         "StatefulSet serviceName must name a headless Service")
    containers = [c for c in pod["containers"] if c["name"] == "locd"]
    if len(containers) != 1:
        return errors + ["StatefulSet: no container named locd"]
    c = containers[0]
    for ef in c.get("envFrom", []):
        if "configMapRef" in ef:
            need(ef["configMapRef"]["name"] == cm["metadata"]["name"], "envFrom names a ConfigMap that does not exist")
    for e in c.get("env", []):
        env[e["name"]] = e.get("value")
    ports = {p["name"]: p["containerPort"] for p in c.get("ports", [])}

    # The gRPC port: LOCD_LISTEN == container port "grpc" == every probe's grpc.port.
    grpc_port = port_of(env.get("LOCD_LISTEN"), "LOCD_LISTEN")
    need(ports.get("grpc") == grpc_port, f"container port 'grpc' ({ports.get('grpc')}) != LOCD_LISTEN port {grpc_port}")
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        p = c.get(probe)
        need(p is not None, f"{probe} missing")
        if p is None:
            continue
        need("grpc" in p, f"{probe} must be a native gRPC probe (grpc.health.v1)")
        if "grpc" in p:
            need(p["grpc"].get("port") == grpc_port, f"{probe} port {p['grpc'].get('port')} != gRPC port {grpc_port}")
            need(p["grpc"].get("service", "") == "", f"{probe} checks service '{p['grpc'].get('service')}', not ''")
    http_port = port_of(env.get("LOCD_HTTP_LISTEN"), "LOCD_HTTP_LISTEN")
    need(ports.get("metrics") == http_port, f"container port 'metrics' != LOCD_HTTP_LISTEN port {http_port}")
    ann = spec["template"]["metadata"].get("annotations", {})
    need(str(ann.get("prometheus.io/port")) == str(http_port), "prometheus.io/port annotation != metrics port")
    need(env.get("LOCD_ALLOW_PLAINTEXT") == "true" or env.get("LOCD_TLS_CERT"),
         "a non-loopback LOCD_LISTEN needs TLS or LOCD_ALLOW_PLAINTEXT (locd exits 2 otherwise)")

    # The data dir lives on the volume claim (in a subdirectory: lost+found).
    claims = [t["metadata"]["name"] for t in spec.get("volumeClaimTemplates", [])]
    need(len(claims) == 1, f"expected one volumeClaimTemplate, found {len(claims)}")
    mounts = {vm["name"]: vm["mountPath"] for vm in c.get("volumeMounts", [])}
    data_dir = env.get("LOCD_DATA_DIR", "")
    for claim in claims:
        need(claim in mounts, f"volume claim '{claim}' is not mounted")
        if claim in mounts:
            mp = mounts[claim].rstrip("/")
            need(os.path.normpath(data_dir) == mp or os.path.normpath(data_dir).startswith(mp + "/"),
                 f"LOCD_DATA_DIR '{data_dir}' is not on the data volume mounted at '{mp}'")
            need(os.path.normpath(data_dir) != mp,
                 "LOCD_DATA_DIR must be a subdirectory of the volume (a fresh ext4 volume holds lost+found)")
    for t in spec.get("volumeClaimTemplates", []):
        need(t["spec"].get("accessModes") == ["ReadWriteOnce"], "the data claim must be ReadWriteOnce (one replica each)")
        need("storage" in t["spec"].get("resources", {}).get("requests", {}), "the data claim has no storage request")

    # Grace: SIGKILL only after locd's own shutdown grace (+ its final flush).
    grace_s = pod.get("terminationGracePeriodSeconds")
    shutdown_ms = int(env.get("LOCD_SHUTDOWN_GRACE_MS", "5000"))
    need(grace_s is not None and grace_s * 1000 >= shutdown_ms + 10000,
         f"terminationGracePeriodSeconds {grace_s} must exceed LOCD_SHUTDOWN_GRACE_MS ({shutdown_ms} ms) by >= 10 s")

    # Resources from the measured figures: both cpu and memory, requests <= limits.
    res = c.get("resources", {})
    for part in ("requests", "limits"):
        for r in ("cpu", "memory"):
            need(r in res.get(part, {}), f"resources.{part}.{r} missing")

    def cpu(v):
        v = str(v)
        return float(v[:-1]) / 1000 if v.endswith("m") else float(v)

    def mem(v):
        units = {"Ki": 2**10, "Mi": 2**20, "Gi": 2**30}
        v = str(v)
        return float(v[:-2]) * units[v[-2:]] if v[-2:] in units else float(v)

    if all(r in res.get(p, {}) for p in ("requests", "limits") for r in ("cpu", "memory")):
        need(cpu(res["requests"]["cpu"]) <= cpu(res["limits"]["cpu"]), "cpu request > limit")
        need(mem(res["requests"]["memory"]) <= mem(res["limits"]["memory"]), "memory request > limit")
        need(int(env.get("LOCD_WORKERS", "0")) <= max(1, cpu(res["limits"]["cpu"])), "LOCD_WORKERS above the cpu limit")

    # Non-root, as the image.
    final = dockerfile_final_stage(m["dockerfile"])
    user = [l.split()[1] for l in final if l.startswith("USER ")]
    need(user, "deploy/Dockerfile's final stage sets no USER")
    if user:
        uid = int(user[-1].split(":")[0])
        need(pod.get("securityContext", {}).get("runAsUser") == uid, f"runAsUser != the image's USER {uid}")
        need(pod.get("securityContext", {}).get("fsGroup") is not None, "fsGroup missing (the PVC must be writable)")
    need(pod.get("securityContext", {}).get("runAsNonRoot") is True, "runAsNonRoot must be true")
    volumes = [l for l in final if l.startswith("VOLUME ")]
    for claim in claims:
        if claim in mounts:
            need(any(mounts[claim] in v for v in volumes), f"the image declares no VOLUME {mounts[claim]}")
    need(any(l.startswith("ENTRYPOINT [") for l in final), "the image's ENTRYPOINT must be exec form")
    image_env = " ".join(l for l in final if l.startswith("ENV "))
    need(f"LOCD_DATA_DIR={data_dir}" in image_env, "the image's LOCD_DATA_DIR differs from the ConfigMap's")

    # The admin key: a file from a mounted Secret that exists and has that key.
    key_file = env.get("LOCD_ADMIN_KEY_FILE")
    need(key_file is not None, "LOCD_ADMIN_KEY_FILE not set (the admin key comes from a Secret file)")
    need("LOCD_ADMIN_KEY" not in env, "the admin key must not be a plain environment value")
    if key_file:
        vols = {v["name"]: v for v in pod.get("volumes", [])}
        ok = False
        for vm in c.get("volumeMounts", []):
            v = vols.get(vm["name"])
            if v and "secret" in v and key_file.startswith(vm["mountPath"].rstrip("/") + "/"):
                rel = key_file[len(vm["mountPath"].rstrip("/")) + 1:]
                items = {i["path"]: i["key"] for i in v["secret"].get("items", [])}
                key = items.get(rel, rel)
                secrets = [d for d in docs if d["kind"] == "Secret" and d["metadata"]["name"] == v["secret"]["secretName"]]
                ok = bool(secrets) and key in {**secrets[0].get("data", {}), **secrets[0].get("stringData", {})}
        need(ok, f"LOCD_ADMIN_KEY_FILE '{key_file}' is not a key of a mounted Secret")

    # Services and PDBs select existing pods; target ports exist.
    proxy = one(docs, "Deployment", "locd-proxy")
    workloads = [(pod_labels, c), (proxy["spec"]["template"]["metadata"]["labels"],
                                   proxy["spec"]["template"]["spec"]["containers"][0])]
    for d in docs:
        if d["kind"] == "Service":
            sel = dict(d["spec"].get("selector", {}))
            pod_name = sel.pop("statefulset.kubernetes.io/pod-name", None)
            targets = [w for w in workloads if labels_match(sel, w[0])]
            need(targets, f"Service {d['metadata']['name']} selects no workload")
            if pod_name:
                idx = int(pod_name.rsplit("-", 1)[1])
                need(pod_name.startswith(sts["metadata"]["name"] + "-") and idx < spec["replicas"],
                     f"Service {d['metadata']['name']} selects pod {pod_name}, not a replica of the StatefulSet")
            for p in d["spec"]["ports"]:
                names = {q["name"] for t in targets for q in t[1].get("ports", [])}
                need(p["targetPort"] in names, f"Service {d['metadata']['name']} targets unknown port {p['targetPort']}")
        if d["kind"] == "PodDisruptionBudget":
            need(any(labels_match(d["spec"]["selector"]["matchLabels"], w[0]) for w in workloads),
                 f"PodDisruptionBudget {d['metadata']['name']} selects no workload")
    pdb = [d for d in docs if d["kind"] == "PodDisruptionBudget" and labels_match(d["spec"]["selector"]["matchLabels"], pod_labels)]
    need(pdb and pdb[0]["spec"].get("maxUnavailable") == 1, "the replicas' PodDisruptionBudget must allow one at a time")

    # The proxy: consistent hash on x-tenant over one server per replica, never failing over.
    conf = m["generated"].get("locd-proxy", {}).get("nginx.conf", "")
    need("hash $http_x_tenant consistent;" in conf, "nginx.conf: no 'hash $http_x_tenant consistent'")
    need(re.search(r"grpc_pass\s+grpc://", conf) is not None, "nginx.conf: no grpc_pass")
    need(re.search(r"grpc_next_upstream\s+off;", conf) is not None, "nginx.conf: grpc_next_upstream must be off")
    servers = re.findall(r"^\s*server\s+([\w.-]+):(\d+)([^;]*);", conf, re.M)
    need(len(servers) == spec["replicas"], f"nginx.conf has {len(servers)} upstream servers for {spec['replicas']} replicas")
    service_names = {d["metadata"]["name"] for d in docs if d["kind"] == "Service"}
    for host, port, params in servers:
        need(host in service_names, f"nginx.conf upstream '{host}' is not a Service")
        need(int(port) == grpc_port, f"nginx.conf upstream {host}:{port} is not the gRPC port")
        need("max_fails=0" in params, f"nginx.conf upstream {host}: max_fails=0 missing (no failover to a wrong replica)")
    listen = re.search(r"listen\s+(\d+)\s+http2;", conf)
    need(listen is not None, "nginx.conf: no 'listen PORT http2'")
    pc = proxy["spec"]["template"]["spec"]["containers"][0]
    if listen:
        need({p["containerPort"] for p in pc["ports"]} == {int(listen.group(1))}, "proxy containerPort != nginx listen")

    # compose: the named volume on the image's volume, a health check, the metrics port.
    svc = m["compose"]["services"]["locd"]
    need(any(v.split(":")[1] == "/var/lib/locd" and v.split(":")[0] in m["compose"].get("volumes", {})
             for v in svc.get("volumes", [])), "compose: no named volume on /var/lib/locd")
    need("healthcheck" in svc and "health" in svc["healthcheck"]["test"], "compose: no locctl health check")
    need(any(str(p).endswith(f":{http_port}") for p in svc.get("ports", [])), "compose: the metrics port is not published")
    need(any(str(p).endswith(f":{grpc_port}") for p in svc.get("ports", [])), "compose: the gRPC port is not published")
    return errors


def mutations(m):
    """Broken copies of the manifests, each of which check() must reject."""
    def sts(x):
        return next(d for d in x["docs"] if d["kind"] == "StatefulSet")

    def locd(x):
        return sts(x)["spec"]["template"]["spec"]["containers"][0]

    def cm(x):
        return next(d for d in x["docs"] if d["kind"] == "ConfigMap")

    def probe_port(x):
        locd(x)["livenessProbe"]["grpc"]["port"] = 9464

    def data_dir(x):
        cm(x)["data"]["LOCD_DATA_DIR"] = "/data/locd"

    def data_dir_is_mount(x):
        cm(x)["data"]["LOCD_DATA_DIR"] = "/var/lib/locd"

    def grace(x):
        sts(x)["spec"]["template"]["spec"]["terminationGracePeriodSeconds"] = 5

    def no_limits(x):
        del locd(x)["resources"]["limits"]

    def root(x):
        sts(x)["spec"]["template"]["spec"]["securityContext"]["runAsUser"] = 0

    def proxy_failover(x):
        x["generated"]["locd-proxy"]["nginx.conf"] = x["generated"]["locd-proxy"]["nginx.conf"].replace(" max_fails=0", "")

    def proxy_round_robin(x):
        x["generated"]["locd-proxy"]["nginx.conf"] = x["generated"]["locd-proxy"]["nginx.conf"].replace(
            "hash $http_x_tenant consistent;", "")

    def replicas(x):
        sts(x)["spec"]["replicas"] = 4

    def listen(x):
        cm(x)["data"]["LOCD_LISTEN"] = "0.0.0.0:50052"

    def key_in_env(x):
        locd(x)["env"] = [{"name": "LOCD_ADMIN_KEY", "value": "x" * 20}]

    return [probe_port, data_dir, data_dir_is_mount, grace, no_limits, root, proxy_failover, proxy_round_robin,
            replicas, listen, key_in_env]


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "..")
    m = load(root)
    errors = check(m)
    for e in errors:
        print("FAIL:", e)
    ok = not errors
    for mutate in mutations(m):
        broken = copy.deepcopy(m)
        mutate(broken)
        found = check(broken)
        if not found:
            print(f"FAIL: mutation '{mutate.__name__}' was not detected")
            ok = False
        else:
            print(f"ok: mutation '{mutate.__name__}' detected: {found[0]}")
    print("k8s manifests:", "consistent" if ok else "INCONSISTENT")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
