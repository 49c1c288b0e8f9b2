#!/usr/bin/env bash
# The Kubernetes test (run by .ci/run): deploy/k8s is validated offline, not run (there is no
# cluster here). With kubernetes-validate from PyPI, in a virtual environment made once and cached
# outside the checkout (K8S_VENV, default /var/tmp/k8s-venv):
#  1. kustomization.yaml lists every manifest of deploy/k8s, and each one it lists exists;
#  2. each manifest validates, strictly (unknown fields refused), against the schemas of the
#     oldest and newest Kubernetes versions checked (K8S_VERSIONS), and a broken copy does not
#     (the validator is really strict);
#  3. the pods match the images: uid/gid 10001, non-root, read-only root filesystem, no privilege
#     escalation, all capabilities dropped; every container has CPU requests and limits; the
#     workers' requests equal their limits (the HorizontalPodAutoscaler's shape); no Secret and no
#     key is committed; the NetworkPolicy admits only this application's pods to the router;
#  4. with kubectl (its built-in kustomize), the kustomization renders with secrets from
#     deploy/k8s/prepare.sh into a scratch copy, and everything rendered validates too; the
#     generated configuration is the shipped deploy/zenoh one. Skipped, saying so, without kubectl.
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
# shellcheck source=deploy/test-lib.sh
source deploy/test-lib.sh
venv=${K8S_VENV:-/var/tmp/k8s-venv}
versions=${K8S_VERSIONS:-1.29.0 1.37.0}
if ! "$venv/bin/kubernetes-validate" --version > /dev/null 2>&1; then
    echo "making $venv with kubernetes-validate (once per machine)"
    if ! { python3 -m venv "$venv" && "$venv/bin/pip" install -q kubernetes-validate; }; then
        echo "SKIP: cannot install kubernetes-validate from PyPI into $venv"
        echo "k8s tests: 0 passed, 0 failed (skipped: no kubernetes-validate)"
        exit 0
    fi
fi
validate="$venv/bin/kubernetes-validate"
python="$venv/bin/python"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
started=$SECONDS
k8s=deploy/k8s
listed=$("$python" -c 'import sys, yaml; print("\n".join(yaml.safe_load(open(sys.argv[1]))["resources"]))' "$k8s/kustomization.yaml")
present=$(find "$k8s" -maxdepth 1 -name '*.yaml' ! -name kustomization.yaml -printf '%f\n')

# 1. The kustomization and the files agree.
unlisted=$(comm -13 <(sort <<< "$listed") <(sort <<< "$present"))
missing=$(comm -23 <(sort <<< "$listed") <(sort <<< "$present"))
if [ -z "$unlisted" ] && [ -z "$missing" ]; then
    pass "kustomization.yaml lists every manifest ($(wc -l <<< "$listed") files)"
else
    fail "kustomization.yaml: not listed: ${unlisted:-none}; listed but missing: ${missing:-none}"
fi

# 2. Every listed manifest, strictly, against each version.
files=()
while read -r f; do files+=("$k8s/$f"); done <<< "$listed"
for v in $versions; do
    if "$validate" --strict --quiet -k "$v" "${files[@]}"; then
        pass "every manifest validates strictly against Kubernetes $v"
    else
        fail "a manifest does not validate against Kubernetes $v"
    fi
done
sed 's/readOnlyRootFilesystem: true/readOnlyRootFilesystem: true\n            readOnlyRootFileSystem: true/' \
    "$k8s/worker-deployment.yaml" > "$work/broken.yaml"
if ! "$validate" --strict --quiet "$work/broken.yaml" > /dev/null 2>&1; then
    pass "a manifest with a misspelt field is refused (the validation is strict)"
else
    fail "a misspelt field passed the validation"
fi

# 3. What the images and the engines need, read from the manifests.
policy() {
    "$python" - "$@" <<'PY'
import sys, yaml
problems = []
docs = [d for f in sys.argv[1:] for d in yaml.safe_load_all(open(f)) if d]
kinds = {}
for d in docs:
    kinds.setdefault(d["kind"], []).append(d)
    if d["kind"] == "Secret":
        problems.append(f"a Secret is committed: {d['metadata']['name']}")
for d in kinds.get("Deployment", []) + kinds.get("Job", []):
    name = f"{d['kind']}/{d['metadata']['name']}"
    pod = d["spec"]["template"]["spec"]
    labels = d["spec"]["template"]["metadata"]["labels"]
    if labels.get("app.kubernetes.io/part-of") != "suspension-opt":
        problems.append(f"{name}: its pods are not labelled part-of suspension-opt (the NetworkPolicy admits by it)")
    ps = pod.get("securityContext", {})
    for key, want in [("runAsNonRoot", True), ("runAsUser", 10001), ("runAsGroup", 10001), ("fsGroup", 10001)]:
        if ps.get(key) != want:
            problems.append(f"{name}: pod securityContext.{key} is {ps.get(key)!r}, not {want!r}")
    if ps.get("seccompProfile", {}).get("type") != "RuntimeDefault":
        problems.append(f"{name}: no RuntimeDefault seccomp profile")
    if pod.get("automountServiceAccountToken") is not False:
        problems.append(f"{name}: mounts a service account token")
    for c in pod["containers"]:
        cs = c.get("securityContext", {})
        if cs.get("readOnlyRootFilesystem") is not True or cs.get("allowPrivilegeEscalation") is not False:
            problems.append(f"{name}/{c['name']}: root filesystem not read-only, or privilege escalation allowed")
        if cs.get("capabilities", {}).get("drop") != ["ALL"]:
            problems.append(f"{name}/{c['name']}: capabilities not all dropped")
        r = c.get("resources", {})
        if "cpu" not in r.get("requests", {}) or "cpu" not in r.get("limits", {}):
            problems.append(f"{name}/{c['name']}: no CPU request or limit")
        if d["metadata"]["name"] == "worker" and r["requests"].get("cpu") != r["limits"].get("cpu"):
            problems.append("worker: CPU request differs from its limit")
        if not c["image"].startswith("suspension-opt/"):
            problems.append(f"{name}/{c['name']}: not one of deploy/images/build.sh's images")
job = kinds["Job"][0]["spec"]
if job.get("backoffLimit") != 0 or job["template"]["spec"].get("restartPolicy") != "Never":
    problems.append("the coordinator Job may be retried (a crash loop)")
if not any(v.get("persistentVolumeClaim") for v in job["template"]["spec"]["volumes"]):
    problems.append("the coordinator Job writes into no PersistentVolumeClaim")
hpa = kinds["HorizontalPodAutoscaler"][0]["spec"]["scaleTargetRef"]
if (hpa["kind"], hpa["name"]) != ("Deployment", "worker"):
    problems.append("the HorizontalPodAutoscaler does not scale the workers")
np = kinds["NetworkPolicy"][0]["spec"]
if np["podSelector"]["matchLabels"].get("app.kubernetes.io/name") != "router" or \
        [p["podSelector"]["matchLabels"] for r in np["ingress"] for p in r["from"]] != [{"app.kubernetes.io/part-of": "suspension-opt"}]:
    problems.append("the NetworkPolicy does not admit exactly this application's pods to the router")
for p in problems:
    print("  " + p)
sys.exit(1 if problems else 0)
PY
}
if policy "${files[@]}"; then
    pass "pods: uid 10001, non-root, read-only root, no escalation or capabilities, CPU requests and limits; one-shot Job on a claim; HPA on the workers; router admits only this application; no Secret committed"
else
    fail "the manifests break the rules above"
fi
committed_keys=$(git ls-files "$k8s" | grep -E '\.(key|crt|pem)$|/generated/' || true)
if [ -z "$committed_keys" ]; then
    pass "no certificate or key under $k8s is tracked by git"
else
    fail "tracked secrets: $committed_keys"
fi

# 4. The rendered kustomization (generated Secrets and ConfigMap included).
if command -v kubectl > /dev/null; then
    cp -r "$k8s" "$work/k8s"
    rm -rf "$work/k8s/generated"
    "$k8s/prepare.sh" "$work/k8s/generated" > /dev/null
    if kubectl kustomize "$work/k8s" > "$work/rendered.yaml" 2> "$work/kustomize.err" &&
        "$validate" --strict --quiet "$work/rendered.yaml"; then
        pass "kubectl kustomize renders it ($(grep -c '^kind:' "$work/rendered.yaml") resources) and the rendered output validates"
    else
        fail "the kustomization does not render or the rendered output does not validate"; head -5 "$work/kustomize.err"
    fi
    rendered_config() {
        "$python" - "$work/rendered.yaml" <<'PY'
import sys, yaml
docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
config = [d for d in docs if d["kind"] == "ConfigMap" and d["metadata"]["name"].startswith("zenoh-config-")][0]
ok = config["data"]["router.json5"] == open("deploy/zenoh/router-mtls.json5").read() \
    and config["data"]["client.json5"] == open("deploy/zenoh/client-mtls.json5").read()
# Every Secret and ConfigMap a pod mounts is one that was rendered (kustomize's hashed names).
names = {(d["kind"], d["metadata"]["name"]) for d in docs}
for d in docs:
    if d["kind"] in ("Deployment", "Job"):
        for v in d["spec"]["template"]["spec"]["volumes"]:
            refs = [("Secret", s["secret"]["name"]) for s in v.get("projected", {}).get("sources", []) if "secret" in s]
            refs += [("ConfigMap", v["configMap"]["name"])] if "configMap" in v else []
            for ref in refs:
                if ref not in names:
                    print(f"  {d['metadata']['name']} mounts {ref}, which is not rendered")
                    ok = False
sys.exit(0 if ok else 1)
PY
    }
    check "the rendered configuration is the shipped deploy/zenoh one, and every Secret and ConfigMap mounted is rendered" rendered_config
else
    echo "SKIP (rendering only): no kubectl here; the manifests were validated one by one"
fi
echo "k8s validation: $((SECONDS - started)) s"
summary "k8s tests"
