#!/usr/bin/env bash
# The container test (run by .ci/run). Builds the images, then:
#  1. docker-compose.yml as shipped: router (published on loopback only), coordinator, 3 workers;
#     one worker SIGKILLed mid-run, another cut off the network for 6 s; the front must equal the
#     same-seed in-process run's.
#  2. docker-compose.secure.yml over it, with the shipped mTLS and role configurations loaded as
#     they are and secrets from make-secrets.sh: the run's front is the in-process one; a worker
#     without a client certificate, and one with a certificate of another CA, are refused.
#  3. zenohd with the shipped router-usrpwd.json5 (roles by user name): a worker with a wrong
#     password is refused, the run is unaffected.
# Skips (with a message) only where there is no Docker engine.
set -uo pipefail
cd "$(dirname "$0")/.."
if ! docker info > /dev/null 2>&1; then
    echo "SKIP: no Docker engine here; the container test needs one"
    echo "container tests: 0 passed, 0 failed (skipped: no Docker engine)"
    exit 0
fi
set -e
# shellcheck source=deploy/test-lib.sh
source deploy/test-lib.sh
deploy/images/build.sh
export COMPOSE_PROJECT_NAME="susptest$$"
work=$(mktemp -d)
out="$work/out" sec="$work/secrets" other="$work/other"
mkdir -p "$out" && chmod 777 "$out"
export OUT_DIR="$out"
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export ROUTER_PUBLISH="127.0.0.1:$port"
# Long enough (about 7 s on 2 cores) that the kill and the 6 s cut-off below fall mid-run.
problem="--problem diagnostic --diagnostic-vars 4 --diagnostic-busy-us 20000 --pop 24 --generations 30 --seed 7 --no-plots"
small="--problem bnh --pop 16 --generations 10 --seed 8 --no-plots"
net="secure$$"
compose() { docker-compose "$@"; }
secure() { docker-compose -f docker-compose.yml -f docker-compose.secure.yml "$@"; }
cleanup() {
    compose down --volumes --timeout 5 > /dev/null 2>&1 || true
    secure down --volumes --timeout 5 > /dev/null 2>&1 || true
    docker rm -f "$net-router" "$net-good" "$net-bad" "$net-coordinator" "$net-nocert" "$net-stranger" > /dev/null 2>&1 || true
    docker network rm "$net" > /dev/null 2>&1 || true
    rm -rf "$work"
}
trap cleanup EXIT
# matches_in_process DIR ARGS...: DIR/front.csv equals the same-seed in-process run's of ARGS.
matches_in_process() {
    local dir=$1 expected same
    shift
    expected=$(mktemp -d)
    reference_front "$expected" "$@"
    same_front "$dir" "$expected" && same=0 || same=1
    rm -rf "$expected"
    return $same
}
coordinator="${COMPOSE_PROJECT_NAME}_coordinator_1"
router="${COMPOSE_PROJECT_NAME}_router_1"

# 1. The shipped docker-compose.yml: a killed and a cut-off worker, the port on loopback only.
export COORDINATOR_ARGS="run $problem --connect tcp/router:7447 --lease-floor-ms 1500 --out /out"
compose up -d --scale worker=3 > /dev/null 2>&1
joined() { docker logs "$coordinator" 2>&1 | grep 'workers: 3 connected' > /dev/null; }
if wait_for 120 joined; then
    docker kill "${COMPOSE_PROJECT_NAME}_worker_1" > /dev/null
    docker network disconnect "${COMPOSE_PROJECT_NAME}_default" "${COMPOSE_PROJECT_NAME}_worker_2"
    sleep 6
    docker network connect "${COMPOSE_PROJECT_NAME}_default" "${COMPOSE_PROJECT_NAME}_worker_2"
    status=$(timeout 300 docker wait "$coordinator")
    published=$(docker port "$router" 7447/tcp)
    if [ "$status" = 0 ] && matches_in_process "$out" $problem; then
        pass "compose: a killed and a cut-off worker, the identical front ($(requeued "$out"))"
    else
        fail "compose: coordinator exited with $status or the front differs"; docker logs --tail 20 "$coordinator"
    fi
    if [ "$published" = "127.0.0.1:$port" ]; then
        pass "compose: the open router is published on loopback only ($published)"
    else
        fail "compose: the router is published on $published"
    fi
else
    fail "compose: 3 workers never joined"; compose logs --tail 20
fi
compose down --volumes --timeout 5 > /dev/null 2>&1 || true

# 2. docker-compose.secure.yml: mutual TLS and roles, the shipped files as they are.
deploy/zenoh/make-secrets.sh "$sec" localhost router > /dev/null
deploy/zenoh/make-certs.sh "$other" localhost router > /dev/null
export SECRETS_DIR="$sec"
rm -rf "${out:?}"/* && export COORDINATOR_ARGS="run $small --out /out"
secure up -d --scale worker=2 > /dev/null 2>&1
network="${COMPOSE_PROJECT_NAME}_default"
client=(-v "$PWD/deploy/zenoh/client-mtls.json5:/etc/zenoh/client.json5:ro" -v "$sec/ca.crt:/run/secrets/ca.crt:ro")
printf '{ transport: { link: { tls: { root_ca_certificate: "/run/secrets/ca.crt" } } } }\n' > "$work/ca-only.json5"
chmod 644 "$work/ca-only.json5"
docker run -d --name "$net-nocert" --network "$network" -v "$sec/ca.crt:/run/secrets/ca.crt:ro" \
    -v "$work/ca-only.json5:/etc/zenoh/client.json5:ro" \
    suspension-opt/worker:local --connect tls/router:7447 --zenoh-config /etc/zenoh/client.json5 > /dev/null
chmod 644 "$other"/worker.key
docker run -d --name "$net-stranger" --network "$network" "${client[@]}" \
    -v "$other/worker.crt:/run/secrets/client.crt:ro" -v "$other/worker.key:/run/secrets/client.key:ro" \
    suspension-opt/worker:local --connect tls/router:7447 --zenoh-config /etc/zenoh/client.json5 > /dev/null
status=$(timeout 300 docker wait "$coordinator")
if [ "$status" = 0 ] && matches_in_process "$out" $small; then
    pass "secure compose: mutual TLS and roles from the shipped files, the identical front"
else
    fail "secure compose: coordinator exited with $status or the front differs"; secure logs --tail 20
fi
refused() { ! docker logs "$1" 2>&1 | grep 'serving run' > /dev/null && docker logs "$1" 2>&1 | grep 'cannot reach a Zenoh router' > /dev/null; }
if refused "$net-nocert" && refused "$net-stranger"; then
    pass "secure compose: a worker without a certificate and one of another CA are refused"
else
    fail "secure compose: a worker without a proper certificate got in"; docker logs --tail 5 "$net-stranger"
fi
docker rm -f "$net-nocert" "$net-stranger" > /dev/null 2>&1 || true
secure down --volumes --timeout 5 > /dev/null 2>&1 || true

# 3. zenohd with the shipped router-usrpwd.json5: roles by user name, a wrong password refused.
docker network create "$net" > /dev/null
mkdir -p "$work/out3" && chmod 777 "$work/out3"
printf '{ transport: { auth: { usrpwd: { user: "worker", password: "guessed" } } } }\n' > "$work/bad.json5"
chmod 644 "$work/bad.json5"
docker run -d --name "$net-router" --network "$net" -v "$PWD/deploy/zenoh/router-usrpwd.json5:/etc/zenoh/router.json5:ro" \
    -v "$sec/credentials.txt:/run/secrets/credentials.txt:ro" suspension-opt/zenohd:local -c /etc/zenoh/router.json5 > /dev/null
as() { echo -v "$sec/$1-usrpwd.json5:/etc/zenoh/client.json5:ro"; }
probe() { docker run --rm --network "$net" $(as observer) suspension-opt/worker:local --probe --connect "tcp/$net-router:7447" --zenoh-config /etc/zenoh/client.json5 > /dev/null 2>&1; }
wait_for 60 probe
docker run -d --name "$net-bad" --network "$net" -v "$work/bad.json5:/etc/zenoh/client.json5:ro" suspension-opt/worker:local \
    --connect "tcp/$net-router:7447" --zenoh-config /etc/zenoh/client.json5 > /dev/null
docker run -d --name "$net-good" --network "$net" $(as worker) suspension-opt/worker:local \
    --connect "tcp/$net-router:7447" --zenoh-config /etc/zenoh/client.json5 --once > /dev/null
# shellcheck disable=SC2086
docker run --name "$net-coordinator" --network "$net" $(as coordinator) -v "$work/out3:/out" suspension-opt/coordinator:local \
    run $small --connect "tcp/$net-router:7447" --zenoh-config /etc/zenoh/client.json5 --quiet --out /out
status=$(docker wait "$net-coordinator")
if [ "$status" = 0 ] && matches_in_process "$work/out3" $small && refused "$net-bad" && docker logs "$net-good" 2>&1 | grep 'serving run' > /dev/null; then
    pass "usrpwd roles: a wrong password refused, the run unaffected"
else
    fail "usrpwd roles: coordinator $status, or the front differs, or the wrong password got in"; docker logs --tail 5 "$net-bad"
fi

summary "container tests"
