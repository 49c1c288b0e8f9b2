#!/usr/bin/env bash
# One optimisation on a Slurm cluster: this job starts the router (zenohd, mutual TLS and roles)
# and the coordinator on its node, and submits the workers as a job array (workers.sbatch); when
# the run ends it cancels the workers and stops the router. All a user types:
#   sbatch deploy/slurm/optimize.sbatch [coordinator run options, e.g. --problem suspension --pop 100]
# Results: $OUT_DIR (default ./out-JOBID in the submission directory), which also holds
# router.endpoint (the address workers connect to) and workers.jobid. See deploy/slurm/README.md.
#
# Environment (sbatch passes the submitting shell's environment):
#   SECRETS_DIR     what deploy/zenoh/make-secrets.sh wrote, on shared storage (required), made
#                   for the names of the nodes that may run this job (README.md)
#   OUT_DIR         results directory, on shared storage (default $SLURM_SUBMIT_DIR/out-JOBID)
#   SUSPENSION_BIN  directory with coordinator and worker (default: found on PATH)
#   ZENOHD          the zenohd 1.10.2 binary (default: zenohd on PATH; else `coordinator router`)
#   WORKERS         array tasks to submit (default 4; 0 submits none: add workers yourself)
#   WORKER_CPUS     --cpus-per-task of each worker, which is also its thread count (default 4)
#   WORKER_SBATCH_ARGS  more sbatch options for the worker array (partition, time, account...)
#   ROUTER_HOST     the name workers use for this node, one of router.crt's names (default: hostname)
#   ROUTER_BIND     the address the router listens on (default 0.0.0.0)
#   ROUTER_PORT     its port (default 20000 + JOBID % 20000)
#   ROUTER_WAIT_S   how long to wait for the router to answer (default 120)
#SBATCH --job-name=suspension-opt
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=2
#SBATCH --output=suspension-opt-%j.out
set -uo pipefail
log() { echo "$(date -u +%FT%TZ) optimize.sbatch: $*"; }
die() { log "$*"; exit 1; }

job=${SLURM_JOB_ID:?run this with sbatch}
# sbatch runs a copy of this script: find the original, and workers.sbatch beside it.
here=${SLURM_DEPLOY_DIR:-$(dirname "$(scontrol show job "$job" | sed -n 's/^ *Command=\([^ ]*\).*/\1/p')")}
workers_script="$here/workers.sbatch"
[ -r "$workers_script" ] || die "cannot find workers.sbatch beside this script ($here): set SLURM_DEPLOY_DIR"
bin() { if [ -n "${SUSPENSION_BIN:-}" ]; then echo "$SUSPENSION_BIN/$1"; else command -v "$1"; fi; }
coordinator=$(bin coordinator)
worker=$(bin worker)
{ [ -x "$coordinator" ] && [ -x "$worker" ]; } || die "no coordinator or worker binary (set SUSPENSION_BIN)"
secrets=${SECRETS_DIR:?set SECRETS_DIR to what deploy/zenoh/make-secrets.sh wrote (README.md)}
for f in local/router-mtls.json5 local/coordinator-mtls.json5 local/observer-mtls.json5 local/worker-mtls.json5; do
    [ -r "$secrets/$f" ] || die "no $secrets/$f: make the secrets with deploy/zenoh/make-secrets.sh"
done
out=${OUT_DIR:-$SLURM_SUBMIT_DIR/out-$job}
mkdir -p "$out" || die "cannot create $out"
port=${ROUTER_PORT:-$((20000 + job % 20000))}
endpoint="tls/${ROUTER_HOST:-$(hostname)}:$port"
listen="tls/${ROUTER_BIND:-0.0.0.0}:$port"

router_pid="" coordinator_pid="" workers_job=""
# shellcheck disable=SC2317 # (run by the traps)
cleanup() {
    [ -z "$workers_job" ] || scancel "$workers_job" 2> /dev/null || true
    [ -z "$coordinator_pid" ] || kill -TERM "$coordinator_pid" 2> /dev/null || true
    [ -z "$router_pid" ] || kill -HUP "$router_pid" 2> /dev/null || true
}
trap cleanup EXIT
# `scancel JOBID` sends SIGTERM to every process of this job: the coordinator then finishes the
# generation under way and writes the current front (within the cluster's KillWait), so this
# script waits for it, and the router ignores SIGTERM until then (cleanup stops it with SIGHUP).
trap 'log "cancelled: the coordinator writes the current front, then the job ends"' TERM

# The router, on this node.
zenohd=${ZENOHD:-$(command -v zenohd || true)}
if [ -n "$zenohd" ]; then
    (trap '' TERM && RUST_LOG=${RUST_LOG:-info,zenoh=warn} exec "$zenohd" -c "$secrets/local/router-mtls.json5" -l "$listen") &
else
    # (`coordinator router` stops on SIGTERM: a scancelled job may lose the generation under way.)
    "$coordinator" router --zenoh-config "$secrets/local/router-mtls.json5" --listen "$listen" &
fi
router_pid=$!
log "router (pid $router_pid) listening on $listen; workers connect to $endpoint"
deadline=$((SECONDS + ${ROUTER_WAIT_S:-120}))
until "$worker" --probe --connect "$endpoint" --zenoh-config "$secrets/local/observer-mtls.json5" 2> /dev/null; do
    kill -0 "$router_pid" 2> /dev/null || { wait "$router_pid"; die "the router exited (status $?) before answering at $endpoint"; }
    [ $SECONDS -lt $deadline ] || die "the router did not answer at $endpoint within ${ROUTER_WAIT_S:-120} s (is ROUTER_HOST one of router.crt's names?)"
    log "waiting for the router at $endpoint"
    sleep 2
done
log "the router answers at $endpoint"
printf '%s\n' "$endpoint" > "$out/router.endpoint.tmp" && mv "$out/router.endpoint.tmp" "$out/router.endpoint"

# The workers: a job array, told the router's address through the environment (and the file).
if [ "${WORKERS:-4}" -gt 0 ]; then
    # shellcheck disable=SC2086
    workers_job=$(sbatch --parsable --array="0-$((${WORKERS:-4} - 1))" --cpus-per-task="${WORKER_CPUS:-4}" \
        --job-name="suspension-opt-workers-$job" --output="$out/worker-%A_%a.out" ${WORKER_SBATCH_ARGS:-} \
        --export="ALL,ROUTER_ENDPOINT=$endpoint,SECRETS_DIR=$secrets" "$workers_script") ||
        die "cannot submit the worker array"
    workers_job=${workers_job%%;*}
    echo "$workers_job" > "$out/workers.jobid"
    log "submitted ${WORKERS:-4} workers as job array $workers_job"
fi

# The coordinator. Its log is this job's output; its results are in $out.
"$coordinator" run "$@" --connect "$endpoint" --zenoh-config "$secrets/local/coordinator-mtls.json5" --out "$out" &
coordinator_pid=$!
# A trapped SIGTERM ends `wait` early: wait again until the coordinator is gone.
while :; do
    wait "$coordinator_pid"
    status=$?
    kill -0 "$coordinator_pid" 2> /dev/null || break
done
coordinator_pid=""
log "the coordinator exited with status $status; results in $out"
exit "$status"
