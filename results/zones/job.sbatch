#!/usr/bin/env bash
#SBATCH --cpus-per-task=2
#SBATCH --time=48:00:00
#SBATCH --requeue
#SBATCH --signal=B:TERM@300
#SBATCH --open-mode=append
# Runs line SLURM_ARRAY_TASK_ID of the job list $1, from the plan directory.
set -euo pipefail
line=$(sed -n "${SLURM_ARRAY_TASK_ID}p" "$1")
exec ${MMDEGAT:-mmdegat} ${line#mmdegat }
