#!/usr/bin/env bash
# The container test (run by .ci/run): build the images, bring up the router, the coordinator and
# 3 workers with docker-compose, SIGKILL one worker mid-run, cut another off the network for
# several seconds, and check that the run completes with a front.csv identical to the same-seed
# in-process run. Skips (with a message) only where there is no Docker engine.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! docker info > /dev/null 2>&1; then
    echo "SKIP: no Docker engine here; the container test needs one"
    exit 0
fi
deploy/images/build.sh
export COMPOSE_PROJECT_NAME="susptest$$"
out=$(mktemp -d)
chmod 777 "$out"
export OUT_DIR="$out"
problem="--problem diagnostic --diagnostic-vars 4 --diagnostic-busy-us 20000 --pop 24 --generations 12 --seed 7 --no-plots"
export COORDINATOR_ARGS="run $problem --connect tcp/router:7447 --lease-floor-ms 1500 --out /out"
cleanup() { docker-compose down --volumes --timeout 5 > /dev/null 2>&1 || true; rm -rf "$out"; }
trap cleanup EXIT
coordinator="${COMPOSE_PROJECT_NAME}_coordinator_1"
network="${COMPOSE_PROJECT_NAME}_default"

docker-compose up -d --scale worker=3 > /dev/null
wait_for() { # wait_for SECONDS COMMAND...
    local deadline=$((SECONDS + $1))
    shift
    until "$@"; do
        [ $SECONDS -lt $deadline ] || { echo "timed out: $*"; docker-compose logs --tail 30; exit 1; }
        sleep 0.5
    done
}
joined() { [ "$(docker logs "$coordinator" 2>&1 | grep -c 'worker joined')" -ge 3 ]; }
wait_for 120 joined
docker kill "${COMPOSE_PROJECT_NAME}_worker_1" > /dev/null
docker network disconnect "$network" "${COMPOSE_PROJECT_NAME}_worker_2"
sleep 6
docker network connect "$network" "${COMPOSE_PROJECT_NAME}_worker_2"
status=$(timeout 300 docker wait "$coordinator")
[ "$status" = 0 ] || { echo "coordinator exited with $status"; docker logs --tail 40 "$coordinator"; exit 1; }

expected=$(mktemp -d)
# shellcheck disable=SC2086
"${CARGO_TARGET_DIR:-target}/release/coordinator" run $problem --quiet --out "$expected"
if cmp -s "$out/front.csv" "$expected/front.csv"; then
    echo "container test passed: the run survived a killed and a cut-off worker with the identical front"
    grep -o '"requeued_[a-z_]*": [0-9]*' "$out/front.json" || true
else
    echo "container test FAILED: front.csv differs from the in-process run"
    diff "$out/front.csv" "$expected/front.csv" | head
    exit 1
fi
rm -rf "$expected"
