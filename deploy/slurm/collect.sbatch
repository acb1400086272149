#!/usr/bin/env bash
# One task of a Slurm job array of `ssgrasp collect`: task I of an array of M tasks collects
# shard I/M of the dataset into OUT/shard-I; `merge.sbatch OUT`, submitted with
# --dependency=afterok on the array, joins them. `submit.sh` submits both.
#
#   sbatch --array=0-3 deploy/slurm/collect.sbatch OUT [COLLECT ARGS...]
#
# COLLECT ARGS are `ssgrasp collect`'s (--samples N --seed S --scene ... --set ...), the same
# for every task; --shard and --out are set here. M is the array's size; the shard index is
# SLURM_ARRAY_TASK_ID − SLURM_ARRAY_TASK_MIN (`--shard auto/M`), so --array=1-4 works too, but
# the array must hold one task per shard (no steps, no subset: rerun one task with
# `ssgrasp collect --shard I/M --resume` by hand).
#
# A task killed by a node failure, preemption or `scontrol requeue` is requeued (--requeue)
# and continues its shard where it stopped: `--resume` is always passed (on a folder without
# a dataset it starts one), and a resumed shard ends with the same samples as an uninterrupted
# one. The binary is $SSGRASP (default: `ssgrasp` on PATH); sbatch exports the submitting
# shell's environment, so `SSGRASP=target/release/ssgrasp sbatch ...` works.
#
#SBATCH --job-name=ssgrasp-collect
#SBATCH --output=%x-%A_%a.out
#SBATCH --open-mode=append
#SBATCH --requeue
#SBATCH --cpus-per-task=1
#SBATCH --ntasks=1
set -euo pipefail

if [ $# -lt 1 ]; then
    echo "usage: sbatch --array=0-(M-1) $0 OUT [COLLECT ARGS...]" >&2
    exit 2
fi
if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
    echo "$0: not a job array task (submit it with sbatch --array=0-(M-1))" >&2
    exit 2
fi
out=$1
shift
ssgrasp=${SSGRASP:-ssgrasp}
m=${SLURM_ARRAY_TASK_COUNT:?SLURM_ARRAY_TASK_COUNT is not set}
i=$((SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-0}))
dir="$out/shard-$i"
mkdir -p "$out"
if [ -f "$dir/manifest.json" ]; then
    echo "ssgrasp-collect: task ${SLURM_ARRAY_JOB_ID}_$SLURM_ARRAY_TASK_ID (restart ${SLURM_RESTART_COUNT:-0}): resuming shard $i/$m in $dir"
else
    echo "ssgrasp-collect: task ${SLURM_ARRAY_JOB_ID}_$SLURM_ARRAY_TASK_ID (restart ${SLURM_RESTART_COUNT:-0}): starting shard $i/$m in $dir"
fi
# exec: Slurm's signals (requeue, time limit, scancel) reach ssgrasp itself.
exec "$ssgrasp" collect --shard "auto/$m" --resume --out "$dir" "$@"
