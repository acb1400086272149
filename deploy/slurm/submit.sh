#!/usr/bin/env bash
# Submits a sharded collection to Slurm: an array of M `collect.sbatch` tasks, then a
# `merge.sbatch` job that runs once every task succeeded (afterok). Prints the two job ids.
#
#   deploy/slurm/submit.sh M OUT [COLLECT ARGS...]
#   deploy/slurm/submit.sh 8 /shared/ds --samples 20000 --seed 1
#
# OUT must be on a file system every node sees; the shards go to OUT/shard-0 … OUT/shard-(M-1),
# the merged dataset to OUT/dataset. Slurm options come from sbatch's environment variables
# (SBATCH_PARTITION, SBATCH_TIMELIMIT, SBATCH_ACCOUNT, …) or from SBATCH_ARGS (extra sbatch
# options for both jobs, split on spaces); the binary is $SSGRASP (default: `ssgrasp` on PATH,
# resolved here to an absolute path so that the jobs find it).
set -euo pipefail

if [ $# -lt 2 ]; then
    echo "usage: $0 M OUT [COLLECT ARGS...]" >&2
    exit 2
fi
m=$1
out=$2
shift 2
case $m in
'' | *[!0-9]* | 0)
    echo "$0: M must be a positive number of shards, not '$m'" >&2
    exit 2
    ;;
esac
here=$(cd "$(dirname "$0")" && pwd)
bin=${SSGRASP:-ssgrasp}
if ! resolved=$(command -v "$bin"); then
    echo "$0: no ssgrasp binary '$bin' (set SSGRASP=/path/to/ssgrasp)" >&2
    exit 1
fi
SSGRASP=$(realpath "$resolved")
export SSGRASP
mkdir -p "$out"
out=$(realpath "$out")
# shellcheck disable=SC2086 # SBATCH_ARGS is a list of options
if ! array=$(sbatch --parsable ${SBATCH_ARGS:-} --array="0-$((m - 1))" "$here/collect.sbatch" "$out" "$@"); then
    echo "$0: sbatch failed to submit the collect array (its error above)" >&2
    exit 1
fi
array=${array%%;*}
# shellcheck disable=SC2086
if ! merge=$(sbatch --parsable ${SBATCH_ARGS:-} --dependency="afterok:$array" "$here/merge.sbatch" "$out"); then
    echo "$0: the collect array $array is queued but sbatch failed to submit the merge (its error above);" \
        "submit it yourself: sbatch --dependency=afterok:$array $here/merge.sbatch $out" >&2
    exit 1
fi
merge=${merge%%;*}
echo "collect array $array (${m} tasks) -> $out/shard-*; merge $merge -> $out/dataset"
