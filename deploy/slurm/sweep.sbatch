#!/usr/bin/env bash
# One shard of a quadtune sweep per array task. deploy/slurm/submit.sh submits
# it; by hand:
#   sbatch --array=0-99 --export=ALL,PLAN=$PWD/plan.json,OUT=$PWD/run,SHARDS=100 \
#          deploy/slurm/sweep.sbatch
# Environment (exported at submit):
#   PLAN          the plan file (required)
#   OUT           the shard directory, on a file system every node sees (required)
#   SHARDS        N, the number of shards: shard I is task I. Without it,
#                 quadtune takes I and N from SLURM_ARRAY_TASK_ID/_MIN/_STEP/_COUNT,
#                 which is right only for a whole array such as --array=0-99.
#   QUADTUNE_BIN  the quadtune binary (default: quadtune on PATH)
#SBATCH --job-name=quadtune-sweep
#SBATCH --array=0-0
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --time=00:30:00
#SBATCH --output=quadtune-sweep-%A_%a.out
#SBATCH --open-mode=append
#SBATCH --requeue
set -euo pipefail

need() { # VAR HINT: exit 2 unless VAR is set
  [[ -n ${!1:-} ]] || { echo "quadtune-sweep: $1 is not set: $2" >&2; exit 2; }
}
need PLAN "the plan file (sbatch --export=ALL,PLAN=...)"
need OUT "the shard directory (sbatch --export=ALL,OUT=...)"
need SLURM_ARRAY_TASK_ID "not an array task (sbatch --array=...)"
QUADTUNE_BIN=${QUADTUNE_BIN:-quadtune}

args=(sweep "$PLAN"
  --out "$OUT/shard-${SLURM_ARRAY_TASK_ID}.jsonl"
  --threads "${SLURM_CPUS_PER_TASK:-1}")
if [[ -n ${SHARDS:-} ]]; then
  args+=(--shard "${SLURM_ARRAY_TASK_ID}/${SHARDS}")
fi

echo "quadtune-sweep: task ${SLURM_ARRAY_TASK_ID} of job ${SLURM_ARRAY_JOB_ID:-?} on $(hostname), restart ${SLURM_RESTART_COUNT:-0}" >&2
exec "$QUADTUNE_BIN" "${args[@]}"
