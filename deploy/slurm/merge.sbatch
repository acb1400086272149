#!/usr/bin/env bash
# Joins the shards OUT/shard-* that `collect.sbatch` wrote into one dataset, OUT/dataset.
# Submit it to run after the whole array succeeded (`submit.sh` does both):
#
#   sbatch --dependency=afterok:ARRAY_JOB_ID deploy/slurm/merge.sbatch OUT
#
# `ssgrasp merge` refuses a missing, repeated or incomplete shard with an error naming it, and
# writes OUT/dataset whole or not at all. A failed collect task cancels this job
# (--kill-on-invalid-dep) instead of leaving it pending. The binary is $SSGRASP (default: `ssgrasp` on PATH).
#
#SBATCH --job-name=ssgrasp-merge
#SBATCH --output=%x-%j.out
#SBATCH --kill-on-invalid-dep=yes
#SBATCH --cpus-per-task=1
#SBATCH --ntasks=1
set -euo pipefail

if [ $# -ne 1 ]; then
    echo "usage: sbatch --dependency=afterok:ARRAY_JOB_ID $0 OUT" >&2
    exit 2
fi
out=$1
ssgrasp=${SSGRASP:-ssgrasp}
shopt -s nullglob
parts=("$out"/shard-*)
if [ ${#parts[@]} -eq 0 ]; then
    echo "$0: no shard folders in $out (did the collect array run?)" >&2
    exit 1
fi
echo "ssgrasp-merge: ${#parts[@]} shards in $out -> $out/dataset"
exec "$ssgrasp" merge --out "$out/dataset" "${parts[@]}"
