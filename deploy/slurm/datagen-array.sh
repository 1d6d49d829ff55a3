#!/usr/bin/env bash
# Generate a large counting dataset as a Slurm array job, then merge and publish it.
#
#   sbatch deploy/slurm/datagen-array.sh            # submits the array and the merge step
#
# Task i renders slice i (episodes with id % NUM_SHARDS == i) and publishes it to object storage
# (or a shared file system: BUCKET=file:///shared/phasebench/jobs/...). The merge step runs once
# every task succeeded (afterok) and fetches the slices from their URLs. Same arguments and seed
# everywhere but --shard-index: the merged dataset is byte-identical to a single run.
#SBATCH --job-name=phasebench-datagen
#SBATCH --array=0-15
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=12:00:00
#SBATCH --output=logs/%x-%A_%a.out
set -euo pipefail

NUM_SHARDS=${NUM_SHARDS:-16}
EPISODES=${EPISODES:-10000}
BUCKET=${BUCKET:-s3://my-bucket/phasebench/jobs/counting-10k}
PUBLISH=${PUBLISH:-s3://my-bucket/phasebench/datasets/counting-96px}
SCRATCH=${SCRATCH:-${TMPDIR:-/tmp}/phasebench-$USER}

if [ "${1:-}" = "--merge" ]; then
  slices=()
  for i in $(seq 0 $((NUM_SHARDS - 1))); do slices+=("$BUCKET/slice-$i"); done
  PHASEBENCH_CACHE="$SCRATCH/cache" phasebench dataset merge "${slices[@]}" --out "$SCRATCH/merged" --force
  phasebench dataset validate "$SCRATCH/merged"
  phasebench dataset publish "$SCRATCH/merged" "$PUBLISH" --revision "${REVISION:-v1}"
  exit 0
fi

if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  echo "submit with sbatch (it then queues the merge step after the array)" >&2
  exit 2
fi

i=$SLURM_ARRAY_TASK_ID
slice="$SCRATCH/slice-$i"
# A requeued task resumes its staged episodes; a finished slice is not regenerated.
[ -f "$slice/.staging/slice.json" ] ||
  phasebench datagen --task counting --episodes "$EPISODES" --resolution "${RESOLUTION:-96}" --seed 0 \
    --shard-index "$i" --num-shards "$NUM_SHARDS" --out "$slice" --resume
phasebench dataset publish "$slice" "$BUCKET/slice-$i"

# The first task queues the merge once the whole array has succeeded.
if [ "$i" = "0" ]; then
  sbatch --dependency="afterok:$SLURM_ARRAY_JOB_ID" --job-name=phasebench-merge \
    --cpus-per-task=2 --mem=8G --export=ALL "$0" --merge
fi
