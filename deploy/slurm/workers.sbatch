#!/usr/bin/env bash
# Funnel workers as a Slurm array job: each array task is one worker that leases jobs until the
# coordinator has nothing queued or running, then exits.
#
#   export FUNNEL_COORDINATOR=http://<coordinator-host>:50051
#   sbatch --array=0-15 deploy/slurm/workers.sbatch
#
# The token is read from $FUNNEL_TOKEN_FILE (default ~/.funnel/token, mode 600). A task that is
# cancelled or reaches its time limit gets SIGTERM first (--signal below) and gives its job back.
#SBATCH --job-name=funnel-worker
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=12:00:00
#SBATCH --signal=TERM@120
#SBATCH --output=funnel-worker-%A_%a.log
set -euo pipefail

: "${FUNNEL_COORDINATOR:?set FUNNEL_COORDINATOR to the coordinator URL}"
TOKEN_FILE="${FUNNEL_TOKEN_FILE:-$HOME/.funnel/token}"
FUNNEL_BIN="${FUNNEL_BIN:-$PWD/target/release}"
# One work dir for every task of the array: a job a task was stopped in (scancel, time limit,
# a lost node) continues from its saved training state on whichever task leases it next, so
# put it on the cluster's shared file system (FUNNEL_WORK_DIR); the default is node-local.
WORK="${FUNNEL_WORK_DIR:-${TMPDIR:-/tmp}/funnel-${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}}"
mkdir -p "$WORK"

# exec so that Slurm's SIGTERM reaches the worker itself
exec "$FUNNEL_BIN/worker" run \
    --coordinator "$FUNNEL_COORDINATOR" \
    --token-file "$TOKEN_FILE" \
    --threads "${SLURM_CPUS_PER_TASK:-1}" \
    --id "slurm-${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}-${SLURM_ARRAY_TASK_ID:-0}" \
    --work-dir "$WORK" \
    --until-drained
