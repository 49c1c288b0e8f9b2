#!/usr/bin/env bash
# The Docker Swarm test (run by .ci/run): deploy/swarm/stack.yml on a single-node swarm on
# loopback (initialised here if this engine is in no swarm, and left again at the end), with the
# secrets of make-secrets.sh as Docker secrets:
#  1. deployed without its router (ROUTER_REPLICAS=0): the coordinator and the workers wait,
#     saying so, and nothing restarts; then the router is scaled up and the run starts;
#  2. workers scaled from 2 to 4 mid-run, one worker task killed; the coordinator (one-shot) ends
#     with status 0, once, and its front equals the same-seed in-process run's;
#  3. a worker with a certificate of another CA is refused and says so.
# Skips (with a message) only where there is no Docker engine or it cannot be a swarm manager.
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
# shellcheck source=deploy/test-lib.sh
source deploy/test-lib.sh
if ! docker info > /dev/null 2>&1; then
    echo "SKIP: no Docker engine here; the swarm test needs one"
    echo "swarm tests: 0 passed, 0 failed (skipped: no Docker engine)"
    exit 0
fi
created_swarm=0
# `docker swarm init` makes the bridge docker_gwbridge, which `swarm leave` keeps: ours to remove.
had_gwbridge=$(docker network inspect docker_gwbridge > /dev/null 2>&1 && echo 1 || echo 0)
case $(docker info --format '{{.Swarm.LocalNodeState}}/{{.Swarm.ControlAvailable}}') in
    active/true) ;;
    inactive/*)
        docker swarm init --advertise-addr 127.0.0.1 --listen-addr 127.0.0.1:2377 > /dev/null || {
            echo "FAIL: docker swarm init"; echo "swarm tests: 0 passed, 1 failed"; exit 1; }
        created_swarm=1 ;;
    *)
        echo "SKIP: this engine is in a swarm but not a manager: it cannot deploy a stack"
        echo "swarm tests: 0 passed, 0 failed (skipped: not a swarm manager)"
        exit 0 ;;
esac
stack="susptest$$"
work=$(mktemp -d)
cleanup() {
    [ -z "${reference:-}" ] || kill "$reference" 2> /dev/null || true
    docker service rm "${stack}_stranger" > /dev/null 2>&1 || true
    docker stack rm "$stack" > /dev/null 2>&1 || true
    # The stack's network goes once its tasks are gone; the secrets made here go with it.
    for _ in $(seq 60); do docker network inspect "${stack}_bus" > /dev/null 2>&1 || break; sleep 0.5; done
    docker secret rm "${stack}_other_crt" "${stack}_other_key" > /dev/null 2>&1 || true
    if [ "$created_swarm" = 1 ]; then
        docker swarm leave --force > /dev/null 2>&1 || true
        [ "$had_gwbridge" = 1 ] || docker network rm docker_gwbridge > /dev/null 2>&1 || true
    fi
    rm -rf "$work"
}
trap cleanup EXIT
set -e
deploy/images/build.sh
set +e
started=$SECONDS
out="$work/out" expected="$work/expected"
mkdir -p "$out" && chmod 777 "$out"
deploy/zenoh/make-secrets.sh "$work/secrets" localhost router > /dev/null
deploy/zenoh/make-certs.sh "$work/other" localhost router > /dev/null
problem=(--problem diagnostic --diagnostic-vars 4 --diagnostic-busy-us 25000 --pop 24 --generations 40 --seed 11 --no-plots)
# The reference run, meanwhile (the swarm waits for its router first).
reference_front "$expected" "${problem[@]}" &
reference=$!

# 1. No router: deployed with ROUTER_REPLICAS=0, everything else waits.
OUT_DIR="$out" SECRETS_DIR="$work/secrets" ROUTER_REPLICAS=0 WORKERS=2 WORKER_THREADS=1 \
    COORDINATOR_ARGS="run ${problem[*]} --lease-floor-ms 1500 --out /out" \
    docker stack deploy --resolve-image never -c deploy/swarm/stack.yml "$stack" > "$work/deploy.log" 2>&1 ||
    { cat "$work/deploy.log"; fail "docker stack deploy"; summary "swarm tests"; exit 1; }
logs() { docker service logs --raw "${stack}_$1" 2>&1; }
tasks() { docker service ps --quiet "${stack}_$1" | wc -l; }
running() { docker service ps --filter desired-state=running --format '{{.CurrentState}}' "${stack}_$1" | grep -c '^Running'; }
waiting() {
    logs coordinator | grep 'waiting for the router: cannot reach a Zenoh router at tls/router:7447' > /dev/null &&
        [ "$(logs worker | grep -c 'cannot reach a Zenoh router at tls/router:7447')" -ge 4 ]
}
if wait_for 90 waiting && sleep 3 && [ "$(running coordinator)" = 1 ] && [ "$(tasks coordinator)" = 1 ] && [ "$(tasks worker)" = 2 ]; then
    pass "no router: the coordinator and 2 workers wait, saying so, without restarts ($(logs coordinator | grep -c 'waiting for the router') coordinator lines)"
else
    fail "no router: the coordinator or the workers did not wait"; logs coordinator | tail -5; docker service ps "${stack}_coordinator" "${stack}_worker"
fi
docker service scale --detach "${stack}_router=1" > /dev/null

# 2. Workers 2 -> 4 mid-run, one task killed.
connected() { logs coordinator | grep "workers: $1 connected" > /dev/null; }
coordinator_container() { docker ps -aq --filter "label=com.docker.swarm.service.name=${stack}_coordinator"; }
if wait_for 120 connected 2; then
    docker service scale --detach "${stack}_worker=4" > /dev/null
    if wait_for 60 connected 4; then
        victim=$(docker ps -q --filter "label=com.docker.swarm.service.name=${stack}_worker" | head -1)
        docker kill "$victim" > /dev/null
        mid_run=$(running coordinator)
        echo "killed worker task ${victim:0:12} at $((SECONDS - started)) s (coordinator running: $mid_run)"
    else
        fail "scaling: 4 workers never joined"; mid_run=0
    fi
else
    fail "the run never started: 2 workers never joined"; logs coordinator | tail -5; mid_run=0
fi

# 3. A worker with a certificate of another CA, as a swarm service with its own secrets.
docker secret create "${stack}_other_crt" "$work/other/worker.crt" > /dev/null
docker secret create "${stack}_other_key" "$work/other/worker.key" > /dev/null
docker service create --detach --quiet --no-resolve-image --name "${stack}_stranger" --network "${stack}_bus" --restart-condition none \
    --config "source=${stack}_client_mtls,target=/etc/zenoh/client.json5" \
    --secret "source=${stack}_ca_crt,target=ca.crt,uid=10001,mode=0400" \
    --secret "source=${stack}_other_crt,target=client.crt,uid=10001,mode=0400" \
    --secret "source=${stack}_other_key,target=client.key,uid=10001,mode=0400" \
    suspension-opt/worker:local --connect tls/router:7447 --zenoh-config /etc/zenoh/client.json5 > /dev/null

container=$(coordinator_container)
status=$(timeout 300 docker wait "$container")
wait "$reference"
if [ "$status" = 0 ] && [ "$mid_run" = 1 ] && [ "$(tasks coordinator)" = 1 ] && same_front "$out" "$expected"; then
    pass "workers 2 -> 4, one killed mid-run: the one-shot coordinator ran once, the identical front ($(requeued "$out"))"
else
    fail "scaling and kill: coordinator status '$status', mid-run '$mid_run', tasks $(tasks coordinator), or the front differs"
    logs coordinator | tail -10
fi
refused() { logs stranger | grep 'cannot reach a Zenoh router at tls/router:7447 (is it up, and do the credentials' > /dev/null && ! logs stranger | grep 'serving run' > /dev/null; }
if wait_for 30 refused; then
    pass "a worker with a certificate of another CA is refused and says so"
else
    fail "the stranger worker got in, or said nothing"; logs stranger | tail -5
fi
healthy() { [ "$(docker inspect --format '{{.State.Health.Status}}' "$(docker ps -q --filter "label=com.docker.swarm.service.name=${stack}_router" | head -1)")" = healthy ]; }
check "the router's health check (worker --probe as an observer, over mutual TLS) reports healthy" wait_for 30 healthy
router_once() { [ "$(tasks router)" = 1 ]; }
check "the router ran as one task throughout (its health check never had it replaced)" router_once
replaced() { [ "$(running worker)" = 4 ] && [ "$(tasks worker)" -ge 5 ]; }
check "the killed worker task was replaced: 4 running" wait_for 30 replaced
echo "swarm run: $((SECONDS - started)) s from deploy to the coordinator's end"
summary "swarm tests"
