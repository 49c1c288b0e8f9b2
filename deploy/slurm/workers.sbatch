#!/usr/bin/env bash
# Workers as a Slurm job array: each array task runs one worker with `srun`, using the CPUs of its
# task (--cpus-per-task) as its threads. optimize.sbatch submits it for you; to add workers to a
# run under way, submit more with the run's router address file (on shared storage):
#   sbatch --array=0-7 --export=ALL,ROUTER_FILE=OUT_DIR/router.endpoint,SECRETS_DIR=... deploy/slurm/workers.sbatch
# Environment:
#   ROUTER_ENDPOINT  the router's address, e.g. tls/node17:27447; or
#   ROUTER_FILE      a file holding it (this waits until it appears: start workers before the run)
#   SECRETS_DIR      what deploy/zenoh/make-secrets.sh wrote (uses local/worker-mtls.json5)
#   SUSPENSION_BIN   directory with the worker binary (default: found on PATH)
# A worker exits when the run it served ends (--once); optimize.sbatch cancels the rest.
#SBATCH --job-name=suspension-opt-workers
#SBATCH --array=0-3
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --output=suspension-opt-worker-%A_%a.out
set -uo pipefail
log() { echo "$(date -u +%FT%TZ) workers.sbatch[${SLURM_ARRAY_TASK_ID:-0}]: $*"; }
worker=${SUSPENSION_BIN:+$SUSPENSION_BIN/worker}
worker=${worker:-$(command -v worker)} || { log "no worker binary (set SUSPENSION_BIN)"; exit 1; }
config="${SECRETS_DIR:?set SECRETS_DIR to what deploy/zenoh/make-secrets.sh wrote}/local/worker-mtls.json5"
[ -r "$config" ] || { log "no $config: make the secrets with deploy/zenoh/make-secrets.sh"; exit 1; }
endpoint=${ROUTER_ENDPOINT:-}
if [ -z "$endpoint" ]; then
    file=${ROUTER_FILE:?set ROUTER_ENDPOINT or ROUTER_FILE}
    until [ -s "$file" ]; do
        log "waiting for the router's address in $file"
        sleep 5
    done
    endpoint=$(cat "$file")
fi
cpus=${SLURM_CPUS_PER_TASK:-1}
log "worker with $cpus threads, router $endpoint"
# The worker retries an unreachable router itself, with a log line each time.
exec srun --ntasks=1 --cpus-per-task="$cpus" "$worker" --connect "$endpoint" --zenoh-config "$config" \
    --threads "$cpus" --once --name "slurm-${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}-${SLURM_ARRAY_TASK_ID:-0}"
