#!/usr/bin/env bash
# The Slurm test (run by .ci/run): a one-node Slurm cluster on loopback (slurm-wlm and munge from
# Debian's packages, installed once if missing; munged, slurmctld and slurmd started here with a
# generated slurm.conf and stopped at the end), then deploy/slurm as a user would use it:
#  1. one worker array task submitted before the run, with only the router's address file: it
#     waits, saying so;
#  2. `sbatch deploy/slurm/optimize.sbatch`: router, coordinator and a 2-task worker array; one
#     array task scancelled mid-run; the coordinator job completes (exit 0) and its front equals
#     the same-seed in-process run's;
#  3. a worker array task with a client certificate of another CA is refused and says so;
#  4. `scancel` of an optimisation mid-run: its coordinator writes the current front.
# Skips (with a message) only where Slurm cannot be installed (no apt-get, or not root).
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
# shellcheck source=deploy/test-lib.sh
source deploy/test-lib.sh
root=$PWD
if ! command -v slurmctld > /dev/null || ! command -v munged > /dev/null; then
    if [ "$(id -u)" != 0 ] || ! command -v apt-get > /dev/null; then
        echo "SKIP: Slurm is not installed and cannot be installed here (needs root and apt-get)"
        echo "slurm tests: 0 passed, 0 failed (skipped: no Slurm)"
        exit 0
    fi
    echo "installing slurm-wlm and munge from Debian's packages (once per machine)"
    { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge; } > /tmp/slurm-install.log 2>&1 || {
        tail -5 /tmp/slurm-install.log
        echo "SKIP: apt-get could not install slurm-wlm and munge (log: /tmp/slurm-install.log)"
        echo "slurm tests: 0 passed, 0 failed (skipped: no Slurm)"
        exit 0
    }
fi
set -e
cargo build --release -q -p coordinator -p worker
# ZENOHD= (empty) runs the router as `coordinator router` instead.
zenohd=${ZENOHD-$(deploy/zenoh/install-zenohd.sh)}
set +e
work=$(mktemp -d /tmp/slurm-test.XXXXXX)
chmod 755 "$work"
export SLURM_CONF="$work/slurm.conf"
cleanup() {
    [ -z "${reference:-}" ] || kill "$reference" 2> /dev/null || true
    # Only this test's cluster is reachable through SLURM_CONF: cancel what is left on it.
    scancel --user="$(id -un)" > /dev/null 2>&1 && sleep 2
    for f in slurmd slurmctld munged; do [ -s "$work/$f.pid" ] && kill "$(cat "$work/$f.pid")" 2> /dev/null; done
    sleep 1
    rm -rf "$work"
}
trap cleanup EXIT
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

cluster_start=$SECONDS
# A one-node cluster: munged on its own socket and key, slurmctld and slurmd on free loopback ports.
mungekey --create --keyfile="$work/munge.key" > /dev/null 2>&1
munged --force --socket="$work/munge.sock" --key-file="$work/munge.key" --log-file="$work/munged.log" \
    --pid-file="$work/munged.pid" --seed-file="$work/munged.seed"
host=$(hostname -s)
mkdir -p "$work/state" "$work/spool"
cat > "$SLURM_CONF" <<CONF
ClusterName=susptest$$
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$(free_port)
SlurmdPort=$(free_port)
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$work/munge.sock
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SlurmdParameters=config_overrides
MpiDefault=none
ReturnToService=2
KillWait=10
MinJobAge=600
NodeName=$host NodeAddr=127.0.0.1 CPUs=8 State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
idle() { sinfo -h -o %T 2> /dev/null | grep idle > /dev/null; }
if ! wait_for 30 idle; then
    fail "the one-node Slurm cluster did not come up"; tail -5 "$work/slurmctld.log" "$work/slurmd.log"
    summary "slurm tests"; exit 1
fi
echo "Slurm $(sinfo -V) up on $host (loopback) in $((SECONDS - cluster_start)) s"
started=$SECONDS

out="$work/out" expected="$work/expected"
mkdir -p "$out"
deploy/zenoh/make-secrets.sh "$work/secrets" localhost "$host" > /dev/null
# Another CA's client certificate, beside our CA (so that the router itself is trusted).
deploy/zenoh/make-secrets.sh "$work/other" localhost > /dev/null
cp "$work/secrets/ca.crt" "$work/other/ca.crt"
problem=(--problem diagnostic --diagnostic-vars 4 --diagnostic-busy-us 25000 --pop 24 --generations 40 --seed 13 --no-plots)
reference_front "$expected" "${problem[@]}" &
reference=$!
target=${CARGO_TARGET_DIR:-target}
[[ $target = /* ]] || target="$root/$target"
export SUSPENSION_BIN="$target/release" ZENOHD="$zenohd"

# 1. A worker submitted before the run: it only has the address file, and waits for it.
early=$(SECRETS_DIR="$work/secrets" ROUTER_FILE="$out/router.endpoint" \
    sbatch --parsable --array=0 --cpus-per-task=1 --output="$out/early-%A_%a.out" deploy/slurm/workers.sbatch)
early_waits() { grep -q "waiting for the router's address in $out/router.endpoint" "$out/early-${early}_0.out" 2> /dev/null; }
check "a worker started before the router waits, saying so" wait_for 60 early_waits

# 2. The run: sbatch is all.
job=$(SECRETS_DIR="$work/secrets" OUT_DIR="$out" WORKERS=2 WORKER_CPUS=1 ROUTER_HOST=localhost ROUTER_BIND=127.0.0.1 \
    ROUTER_PORT=$(free_port) sbatch --parsable --output="$out/optimize-%j.out" deploy/slurm/optimize.sbatch \
    "${problem[@]}" --lease-floor-ms 1500)
log="$out/optimize-$job.out"
connected() { grep -q "workers: $1 connected" "$log" 2> /dev/null; }
state() { scontrol show job "$1" 2> /dev/null | grep -o 'JobState=[A-Z_]*' | head -1 | cut -d= -f2; }
if wait_for 120 connected 3; then
    workers=$(cat "$out/workers.jobid")
    scancel "${workers}_1"
    mid_run=$(state "$job")
    echo "scancelled worker task ${workers}_1 at $((SECONDS - started)) s (coordinator job: $mid_run)"
else
    fail "3 workers never joined the run"; tail -20 "$log"; mid_run=none
fi
# 3. A worker with a certificate of another CA.
stranger=$(SECRETS_DIR="$work/other" ROUTER_FILE="$out/router.endpoint" \
    sbatch --parsable --array=0 --cpus-per-task=1 --output="$out/stranger-%A_%a.out" deploy/slurm/workers.sbatch)

done_() { case $(state "$job") in PENDING | RUNNING | CONFIGURING | COMPLETING | "") return 1 ;; esac; }
wait_for 300 done_
final=$(state "$job")
exit_code=$(scontrol show job "$job" | grep -o ' ExitCode=[0-9:]*' | cut -d= -f2)
wait "$reference"
if [ "$final" = COMPLETED ] && [ "$exit_code" = 0:0 ] && [ "$mid_run" = RUNNING ] && same_front "$out" "$expected"; then
    pass "sbatch optimize.sbatch: one of 3 workers scancelled mid-run, the job completed, the identical front ($(requeued "$out"))"
else
    fail "the run: job $final, exit $exit_code, mid-run $mid_run, or the front differs"; tail -20 "$log"
fi
cancelled() { [ "$(state "${workers}_1")" = CANCELLED ]; }
check "the scancelled array task ended CANCELLED" cancelled
refused() {
    grep -q 'cannot reach a Zenoh router at tls/localhost:.*(is it up, and do the credentials' "$out/stranger-${stranger}_0.out" 2> /dev/null &&
        ! grep -q 'serving run' "$out/stranger-${stranger}_0.out"
}
if wait_for 30 refused; then
    pass "a worker with a certificate of another CA is refused and says so"
else
    fail "the stranger worker got in, or said nothing"; tail -5 "$out/stranger-${stranger}_0.out"
fi
served() { grep -q 'serving run' "$out/early-${early}_0.out"; }
check "the worker submitted before the run served it" served
stopped() { ! squeue -h -j "$(cat "$out/workers.jobid")" 2> /dev/null | grep . > /dev/null; }
check "the run's worker array is gone when the run ends" wait_for 30 stopped
echo "slurm run: $((SECONDS - started)) s from the first sbatch to the end"

# 4. scancel of the optimisation itself, mid-run: the coordinator writes the current front.
out2="$work/out2"
mkdir -p "$out2"
job2=$(SECRETS_DIR="$work/secrets" OUT_DIR="$out2" WORKERS=1 WORKER_CPUS=1 ROUTER_HOST=localhost ROUTER_BIND=127.0.0.1 \
    ROUTER_PORT=$(free_port) sbatch --parsable --output="$out2/optimize-%j.out" deploy/slurm/optimize.sbatch \
    --problem diagnostic --diagnostic-vars 4 --diagnostic-busy-us 2000 --pop 24 --generations 100000 --seed 5 --no-plots)
generations() { grep -q 'gen .*workers 1' "$out2/optimize-$job2.out" 2> /dev/null; }
wait_for 120 generations && scancel "$job2"
ended() { case $(state "$job2") in PENDING | RUNNING | CONFIGURING | COMPLETING | "") return 1 ;; esac; }
wait_for 60 ended
stopped_early() { grep -q '"stopped_early": true' "$out2/front.json" 2> /dev/null && grep -q 'stopped at generation' "$out2/optimize-$job2.out"; }
if stopped_early; then
    pass "scancel of the optimisation mid-run: the coordinator wrote the current front ($(grep -o 'stopped at generation [0-9]*' "$out2/optimize-$job2.out"))"
else
    fail "scancel of the optimisation: no current front written"; tail -5 "$out2/optimize-$job2.out"
fi
summary "slurm tests"
