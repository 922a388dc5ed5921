#!/usr/bin/env bash
# Submit the plan to Slurm from the plan directory: `bash slurm.sh`.
# Set MMDEGAT to the binary's path if `mmdegat` is not on PATH on the nodes.
set -euo pipefail
cd "$(dirname "$0")"
train=$(sbatch --parsable --array=1-48 job.sbatch train_jobs.txt)
eval=$(sbatch --parsable --dependency=afterok:$train --array=1-72 job.sbatch eval_jobs.txt)
sbatch --dependency=afterok:$eval --wrap "${MMDEGAT:-mmdegat} report runs --out ."
