#!/bin/bash
# `vigil reproduce` as a Slurm job array: task K of N runs slice K/N of the grid into
# $GRID_ROOT/shard-K; afterwards one command builds the report from all slices:
#
#   sbatch --array=1-8 scripts/slurm/reproduce.sbatch            # PRESET=paper by default
#   vigil reproduce --merge reproduce-grid/shard-* --out reproduce-report
#
# Environment: PRESET (tiny, quick, paper), GRID_ROOT (shared storage every node sees;
# default reproduce-grid), VIGIL (the vigil binary; default `vigil` on PATH). A requeued or
# resubmitted task continues its slice: finished runs are skipped, killed ones resumed.
#SBATCH --job-name=vigil-reproduce
#SBATCH --array=1-8
#SBATCH --cpus-per-task=2
#SBATCH --output=vigil-reproduce-%A_%a.log
set -euo pipefail
: "${SLURM_ARRAY_TASK_ID:?submit this script with sbatch --array=1-N}"
count="${SLURM_ARRAY_TASK_MAX:?submit this script with sbatch --array=1-N}"
root="${GRID_ROOT:-reproduce-grid}"
exec "${VIGIL:-vigil}" reproduce --preset "${PRESET:-paper}" \
    --shard "${SLURM_ARRAY_TASK_ID}/${count}" --out "${root}/shard-${SLURM_ARRAY_TASK_ID}" \
    --jobs "${SLURM_CPUS_PER_TASK:-1}" --resume
