#!/usr/bin/env bash
# The container test (run by .ci/run): build the images, bring up the router, the coordinator and
# 3 workers with docker-compose, SIGKILL one worker mid-run, cut another off the network for
# several seconds, and check that the run completes with a front.csv identical to the same-seed
# in-process run. Then, on zenohd with user/password authentication, check that a worker with
# wrong credentials is refused while the run goes on unaffected. Skips (with a message) only
# where there is no Docker engine.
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
secure="secure$$"
sec=$(mktemp -d)
cleanup() {
    docker-compose down --volumes --timeout 5 > /dev/null 2>&1 || true
    docker rm -f "$secure-router" "$secure-good" "$secure-bad" "$secure-coordinator" > /dev/null 2>&1 || true
    docker network rm "$secure" > /dev/null 2>&1 || true
    rm -rf "$out" "$sec"
}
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

# Phase 2: zenohd with user/password authentication.
chmod 755 "$sec"
printf 'coordinator:c-secret\nworker:w-secret\n' > "$sec/credentials.txt"
cat > "$sec/router.json5" <<'JSON'
{ mode: "router", listen: { endpoints: ["tcp/0.0.0.0:7447"] }, scouting: { multicast: { enabled: false } },
  plugins_loading: { enabled: false },
  transport: { auth: { usrpwd: { user: "router", password: "r-secret", dictionary_file: "/etc/zenoh/credentials.txt" } } } }
JSON
client() { echo "{ transport: { auth: { usrpwd: { user: \"$1\", password: \"$2\" } } } }" > "$sec/$3"; }
client coordinator c-secret coordinator.json5
client worker w-secret good.json5
client worker guessed bad.json5
chmod 644 "$sec"/*
mkdir -p "$sec/out" && chmod 777 "$sec/out"
docker network create "$secure" > /dev/null
mount=(-v "$sec:/etc/zenoh:ro")
docker run -d --name "$secure-router" --network "$secure" "${mount[@]}" suspension-opt/zenohd:local -c /etc/zenoh/router.json5 > /dev/null
probe() { docker run --rm --network "$secure" "${mount[@]}" suspension-opt/worker:local --probe --connect "tcp/$secure-router:7447" --zenoh-config /etc/zenoh/good.json5 > /dev/null 2>&1; }
wait_for 60 probe
join=(--network "$secure" "${mount[@]}")
docker run -d --name "$secure-bad" "${join[@]}" suspension-opt/worker:local --connect "tcp/$secure-router:7447" --zenoh-config /etc/zenoh/bad.json5 > /dev/null
docker run -d --name "$secure-good" "${join[@]}" suspension-opt/worker:local --connect "tcp/$secure-router:7447" --zenoh-config /etc/zenoh/good.json5 --once > /dev/null
small="--problem bnh --pop 16 --generations 10 --seed 8 --no-plots"
# shellcheck disable=SC2086
docker run --name "$secure-coordinator" "${join[@]}" -v "$sec/out:/out" suspension-opt/coordinator:local \
    run $small --connect "tcp/$secure-router:7447" --zenoh-config /etc/zenoh/coordinator.json5 --quiet --out /out
status=$(docker wait "$secure-coordinator")
[ "$status" = 0 ] || { echo "secured coordinator exited with $status"; docker logs "$secure-coordinator" | tail; exit 1; }
expected=$(mktemp -d)
# shellcheck disable=SC2086
"${CARGO_TARGET_DIR:-target}/release/coordinator" run $small --quiet --out "$expected"
cmp -s "$sec/out/front.csv" "$expected/front.csv" || { echo "secured run: front.csv differs"; exit 1; }
rm -rf "$expected"
bad_log=$(docker logs "$secure-bad" 2>&1)
if echo "$bad_log" | grep -q "serving run" || ! echo "$bad_log" | grep -q "credentials"; then
    echo "the worker with wrong credentials was not refused as expected:"
    echo "$bad_log" | tail -5
    exit 1
fi
docker logs "$secure-good" 2>&1 | grep -q "serving run" || { echo "the good worker did not serve"; exit 1; }
echo "container security test passed: wrong credentials refused, the run unaffected"
echo "container tests: 2 passed, 0 failed"
