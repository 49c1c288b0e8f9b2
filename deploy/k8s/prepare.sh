#!/usr/bin/env bash
# Makes what deploy/k8s/kustomization.yaml generates its Secrets and ConfigMap from, into
# deploy/k8s/generated/ (ignored by git; or DIR): the bus's certificates (deploy/zenoh/make-secrets.sh,
# the router's certificate for the Service's names) and the shipped router and client
# configurations (deploy/zenoh/router-mtls.json5, client-mtls.json5), which kustomize may only
# read from below the kustomization's directory.
#   deploy/k8s/prepare.sh [DIR] [EXTRA_ROUTER_NAME...]
# Then move DIR/ca.key offline: nothing in the cluster needs it.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
dir=${1:-$here/generated}
[ $# -eq 0 ] || shift
"$here/../zenoh/make-secrets.sh" "$dir" router router.suspension-opt router.suspension-opt.svc \
    router.suspension-opt.svc.cluster.local localhost "$@" > /dev/null
cp "$here/../zenoh/router-mtls.json5" "$here/../zenoh/client-mtls.json5" "$dir/"
echo "wrote $dir: certificates for the router Service and the roles, router-mtls.json5, client-mtls.json5 (move ca.key offline)"
