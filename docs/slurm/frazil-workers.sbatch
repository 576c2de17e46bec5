#!/bin/bash
# Frazil workers on a Slurm cluster: one worker per array task (docs/service.md, "Several
# hosts"). Workers pull their work from the lab's router, so Slurm only has to start
# them; each has a data dir of its own on the node, and its files travel over the fabric.
#
#   sbatch --array=1-8 docs/slurm/frazil-workers.sbatch
#
# Needs on the nodes: frazil-engine on PATH, and the engine credentials the lab's admin
# issued (`frazil-service fabric issue engine --out DIR --connect quic/ROUTER:7447`) in
# $FRAZIL_FABRIC, readable by you only.
#SBATCH --job-name=frazil-workers
#SBATCH --array=1-4
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=16
#SBATCH --time=24:00:00
#SBATCH --output=frazil-worker-%A_%a.log
# SIGTERM two minutes before the time limit: the worker checkpoints its job, hands the
# checkpoint to the service (up to 20 s) and gives the job back; another worker resumes it.
#SBATCH --signal=TERM@120
set -euo pipefail

FRAZIL_FABRIC=${FRAZIL_FABRIC:-$HOME/.frazil/fabric}
DATA=${TMPDIR:-/tmp}/frazil-worker-${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}-${SLURM_ARRAY_TASK_ID:-0}
mkdir -p -m 700 "$DATA"
trap 'rm -rf "$DATA"' EXIT

frazil-engine serve --zenoh "$FRAZIL_FABRIC/zenoh-engine.json5" --data "$DATA" \
  --engine-id "slurm-${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}-${SLURM_ARRAY_TASK_ID:-0}" \
  --threads "${SLURM_CPUS_PER_TASK:-1}" &
worker=$!
# Slurm's TERM reaches this shell; pass it on and wait for the worker's clean stop.
trap 'kill -TERM $worker 2>/dev/null' TERM INT
wait $worker || wait $worker
