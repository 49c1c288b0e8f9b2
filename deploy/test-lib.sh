# Helpers of the container and cluster-engine tests (deploy/test-containers.sh, test-swarm.sh,
# test-slurm.sh, test-k8s.sh), sourced from the repository root. Each check counts once: pass/fail, and summary prints the plain
# "N passed, N failed" line and returns non-zero on any failure.
# shellcheck shell=bash

passed=0 failed=0
pass() { echo "PASS: $*"; passed=$((passed + 1)); }
fail() { echo "FAIL: $*"; failed=$((failed + 1)); }
# check DESCRIPTION COMMAND...: one check, passed when the command succeeds.
check() {
    local what=$1
    shift
    if "$@"; then pass "$what"; else fail "$what"; fi
}
summary() { # summary NAME
    echo "$1: $passed passed, $failed failed"
    [ "$failed" = 0 ]
}

# wait_for SECONDS COMMAND...: retries the command every half second until it succeeds.
wait_for() {
    local deadline=$((SECONDS + $1))
    shift
    until "$@"; do
        [ $SECONDS -lt $deadline ] || { echo "timed out after ${SECONDS}s: $*"; return 1; }
        sleep 0.5
    done
}

coordinator_bin="${CARGO_TARGET_DIR:-target}/release/coordinator"

# reference_front DIR ARGS...: the same-seed in-process run of ARGS into DIR (the reference every
# engine's run must reproduce bit for bit).
reference_front() {
    local dir=$1
    shift
    "$coordinator_bin" run "$@" --quiet --out "$dir"
}

# same_front DIR EXPECTED_DIR: DIR/front.csv equals EXPECTED_DIR/front.csv, byte for byte.
same_front() {
    if cmp -s "$1/front.csv" "$2/front.csv"; then return 0; fi
    diff "$1/front.csv" "$2/front.csv" 2>&1 | head -5
    return 1
}

# requeued DIR: the run's re-queue counters, for the log.
requeued() { grep -o '"requeued_[a-z_]*": [0-9]*' "$1/front.json" 2>/dev/null | tr '\n' ' '; }
