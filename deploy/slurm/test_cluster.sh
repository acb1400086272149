#!/usr/bin/env bash
# The Slurm deployment tested on a real one-node Slurm cluster: Debian's munge, slurmctld and
# slurmd on localhost, started here (state, logs and sockets in a temporary folder) and stopped
# on exit. It submits a 4-task `collect.sbatch` array and the dependent `merge.sbatch` through
# `submit.sh`, requeues one task with `scontrol requeue` while it runs (after it wrote samples),
# and checks that
#   - every task and the merge completed, the requeued task ran twice, resumed its shard
#     (its log: "resuming", restart 1, fewer arrangements this run than in the shard);
#   - the merged dataset is byte-identical (every file: manifest.json and the .npz shards) to
#     the four shards collected by hand (`collect --shard I/4`, no Slurm) and merged;
# and that the Kubernetes manifests in deploy/k8s parse as YAML with an Indexed Job.
#
# Run as root on Debian 12 (installs slurm-wlm and munge with apt when missing):
#   deploy/slurm/test_cluster.sh
# Uses target/release/ssgrasp (built when missing), copied into the temporary folder so that a
# rebuild during the run cannot change it. KEEP=1 keeps the temporary folder.
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
t0=$(date +%s)
say() { echo "slurm-test: [$(($(date +%s) - t0)) s] $*"; }
fail() {
    echo "slurm-test: FAILED: $*" >&2
    exit 1
}

[ "$(id -u)" = 0 ] || fail "run as root (the test cluster's daemons run as root)"
need=()
command -v munged >/dev/null || need+=(munge)
command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v sbatch >/dev/null ||
    need+=(slurm-wlm)
python3 -c 'import yaml' 2>/dev/null || need+=(python3-yaml)
if [ ${#need[@]} -gt 0 ]; then
    say "installing ${need[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

# --- deploy/k8s: the manifests parse, the collect Job is an Indexed Job on a shared volume ---
python3 - "$repo/deploy/k8s/collect-job.yaml" <<'EOF'
import sys, yaml
docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
kinds = [d["kind"] for d in docs]
assert kinds.count("Job") == 2 and "PersistentVolumeClaim" in kinds, kinds
collect = next(d for d in docs if d["kind"] == "Job" and d["metadata"]["name"] == "ssgrasp-collect")
spec = collect["spec"]
assert spec["completionMode"] == "Indexed", spec
m = spec["completions"]
container = spec["template"]["spec"]["containers"][0]
cmd = " ".join(container.get("command", []) + container.get("args", []))
assert f"--shard auto/{m}" in cmd, cmd
claims = [v["persistentVolumeClaim"]["claimName"] for v in spec["template"]["spec"]["volumes"]]
merge = next(d for d in docs if d["kind"] == "Job" and d["metadata"]["name"] == "ssgrasp-merge")
mclaims = [v["persistentVolumeClaim"]["claimName"] for v in merge["spec"]["template"]["spec"]["volumes"]]
assert claims == mclaims, (claims, mclaims)
print(f"slurm-test: deploy/k8s/collect-job.yaml: {len(docs)} documents ({', '.join(kinds)}), Indexed Job of {m}")
EOF

# --- the binary ---
bin="$repo/target/release/ssgrasp"
if [ ! -x "$bin" ]; then
    say "building $bin"
    (cd "$repo" && cargo build --release --bin ssgrasp)
fi
tmp=$(mktemp -d /tmp/ssgrasp-slurm.XXXXXX)
chmod 755 "$tmp"
cp "$bin" "$tmp/ssgrasp"
export SSGRASP="$tmp/ssgrasp"

# --- the cluster ---
mkdir -p "$tmp/munge" "$tmp/state" "$tmp/spool" "$tmp/logs"
chmod 700 "$tmp/munge"
export SLURM_CONF="$tmp/slurm.conf"
cleanup() {
    local rc=$?
    set +e
    if [ -f "$tmp/slurmctld.pid" ] && kill -0 "$(cat "$tmp/slurmctld.pid")" 2>/dev/null; then
        scancel --quiet --user=root 2>/dev/null
        for _ in $(seq 20); do
            [ -z "$(squeue -h 2>/dev/null)" ] && break
            sleep 0.5
        done
    fi
    for d in slurmd slurmctld munged; do
        local f="$tmp/$d.pid"
        [ -f "$f" ] || continue
        local pid
        pid=$(cat "$f")
        kill "$pid" 2>/dev/null
        for _ in $(seq 40); do
            kill -0 "$pid" 2>/dev/null || break
            sleep 0.25
        done
        kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
    done
    if [ "$rc" != 0 ]; then
        for f in "$tmp"/*.log "$tmp"/logs/*; do
            [ -f "$f" ] || continue
            echo "----- $f (last 40 lines)" >&2
            tail -n 40 "$f" >&2
        done
    fi
    if [ "${KEEP:-0}" = 1 ]; then
        echo "slurm-test: kept $tmp" >&2
    else
        rm -rf "$tmp"
    fi
    echo "slurm-test: daemons stopped; exit $rc after $(($(date +%s) - t0)) s" >&2
}
trap cleanup EXIT

dd if=/dev/urandom of="$tmp/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$tmp/munge/munge.key"
munged --force --key-file="$tmp/munge/munge.key" --socket="$tmp/munge/munge.socket" \
    --pid-file="$tmp/munged.pid" --log-file="$tmp/munged.log" --seed-file="$tmp/munge/seed"

host=$(hostname -s)
cat >"$SLURM_CONF" <<EOF
ClusterName=ssgrasp-test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
# cred_expire also sets how long a requeued job waits before it starts again (default 120 s).
AuthInfo=socket=$tmp/munge/munge.socket,cred_expire=10
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/slurmctld.log
SlurmdLogFile=$tmp/slurmd.log
# No systemd or cgroups needed: processes tracked by their parent pids, no task binding.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SlurmdParameters=config_overrides
JobRequeue=1
KillWait=5
MinJobAge=3600
ReturnToService=2
MpiDefault=none
SwitchType=switch/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
NodeName=$host NodeAddr=127.0.0.1 CPUs=$(nproc) RealMemory=1000 State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld
slurmd
say "munged, slurmctld and slurmd started (slurm $(sinfo --version | awk '{print $2}'))"
for _ in $(seq 120); do
    state=$(sinfo -h -N -o %t 2>/dev/null || true)
    [ "$state" = idle ] && break
    sleep 0.5
done
[ "$state" = idle ] || fail "node $host not idle after 60 s (sinfo: '$state')"
say "node $host idle, $(nproc) CPUs"

# --- the sharded collection on Slurm ---
# A small collection (the settings of tests/it/merge.rs), each shard several arrangements so
# that one can be requeued while it runs.
args=(--samples 1600 --views 5 --set label.grasps=16 --set label.max_views=3 --pushes 1 --seed 7)
victim=1
submitted=$(cd "$tmp/logs" && "$repo/deploy/slurm/submit.sh" 4 "$tmp/slurm" "${args[@]}")
echo "$submitted"
array=$(sed -n 's/^collect array \([0-9]*\) .*/\1/p' <<<"$submitted")
merge=$(sed -n 's/.*; merge \([0-9]*\) .*/\1/p' <<<"$submitted")
{ [ -n "$array" ] && [ -n "$merge" ]; } || fail "submit.sh printed no job ids: $submitted"
say "submitted array $array and merge $merge"

# Requeue task $victim once its shard holds samples but is not finished.
shard="$tmp/slurm/shard-$victim"
samples_in() { python3 -c 'import json,sys; c=json.load(open(sys.argv[1]))["counts"]; print(sum(v for s in c.values() for v in s.values()))' "$1" 2>/dev/null || echo 0; }
requeued=0
for _ in $(seq 1200); do
    if [ -f "$shard/manifest.json" ] && [ ! -f "$shard/collect_report.json" ] &&
        [ "$(samples_in "$shard/manifest.json")" -gt 0 ]; then
        n=$(samples_in "$shard/manifest.json")
        scontrol requeue "${array}_${victim}"
        requeued=1
        say "requeued task ${array}_${victim} at $n of its 400 samples"
        break
    fi
    [ -f "$shard/collect_report.json" ] && fail "task $victim finished before it could be requeued"
    sleep 0.1
done
[ "$requeued" = 1 ] || fail "task $victim wrote no samples in 120 s"

# Wait for the array and the merge to leave the queue (no accounting database here: the
# controller keeps finished jobs for MinJobAge, and scontrol reports their states).
for _ in $(seq 600); do
    [ -z "$(squeue -h -j "$array,$merge" 2>/dev/null)" ] && break
    if scontrol -o show job "$array" 2>/dev/null | grep -Eq 'JobState=(FAILED|CANCELLED|TIMEOUT|NODE_FAIL|OUT_OF_MEMORY)'; then
        fail "a collect task failed: $(scontrol -o show job "$array" | grep -o 'JobId=[^ ]* .*JobState=[^ ]*' | cut -c1-200)"
    fi
    sleep 1
done
[ -z "$(squeue -h -j "$array,$merge" 2>/dev/null)" ] || fail "jobs still queued after 600 s: $(squeue)"
states=$(scontrol -o show job "$array"; scontrol -o show job "$merge")
while read -r line; do
    id=$(sed -n 's/^JobId=\([0-9]*\) .*/\1/p' <<<"$line")
    task=$(sed -n 's/.* ArrayTaskId=\([0-9]*\) .*/ task \1/p' <<<"$line")
    st=$(sed -n 's/.* JobState=\([A-Z_]*\) .*/\1/p' <<<"$line")
    ex=$(sed -n 's/.* ExitCode=\([0-9:]*\) .*/\1/p' <<<"$line")
    echo "  job $id$task: $st, exit $ex"
    [ "$st" = COMPLETED ] || fail "job $id$task ended $st (exit $ex)"
done <<<"$states"
[ "$(grep -c 'JobState=COMPLETED' <<<"$states")" = 5 ] || fail "expected 4 tasks and a merge: $states"
say "array and merge completed"

# The requeued task ran twice and resumed.
log="$tmp/logs/ssgrasp-collect-${array}_${victim}.out"
[ -f "$log" ] || fail "no log $log"
grep -q "restart 0): starting shard $victim/4" "$log" || fail "$log: no first start"
grep -q "restart 1): resuming shard $victim/4" "$log" || fail "$log: the requeued run did not resume"
line=$(grep -E '^[0-9]+ of [0-9]+ samples in ' "$log" | tail -n 1)
[[ $line =~ ^400\ of\ 400\ samples.*\(([0-9]+)\ arrangements,\ ([0-9]+)\ this\ run ]] ||
    fail "$log: no final line of 400 samples: '$line'"
total=${BASH_REMATCH[1]} this=${BASH_REMATCH[2]}
{ [ "$this" -ge 1 ] && [ "$this" -lt "$total" ]; } ||
    fail "the resumed run made $this of $total arrangements (expected a part)"
say "task $victim resumed: $line"

# --- the same shards by hand, merged ---
# (explicit --shard I/4, no Slurm variables; as many at once as there are CPUs)
pids=()
for i in 0 1 2 3; do
    env -u SLURM_ARRAY_TASK_ID -u JOB_COMPLETION_INDEX \
        "$SSGRASP" collect --shard "$i/4" --out "$tmp/hand/shard-$i" "${args[@]}" 2>"$tmp/hand-$i.log" &
    pids+=($!)
    if [ ${#pids[@]} -ge "$(nproc)" ] || [ "$i" = 3 ]; then
        for p in "${pids[@]}"; do wait "$p" || fail "hand-run shard failed (logs: $tmp/hand-*.log)"; done
        pids=()
    fi
done
"$SSGRASP" merge --out "$tmp/hand/dataset" "$tmp"/hand/shard-{0,1,2,3} 2>"$tmp/hand-merge.log"
say "hand run: $(tail -n 1 "$tmp/hand-merge.log")"

# Byte for byte: the same file names, every file identical (the merged folder holds only the
# manifest and the shards; no timestamps or paths).
(cd "$tmp/slurm/dataset" && find . -type f | sort) >"$tmp/files-slurm"
(cd "$tmp/hand/dataset" && find . -type f | sort) >"$tmp/files-hand"
diff "$tmp/files-slurm" "$tmp/files-hand" || fail "the merged datasets hold different files"
nfiles=0
while read -r f; do
    cmp "$tmp/slurm/dataset/$f" "$tmp/hand/dataset/$f" || fail "$f differs"
    nfiles=$((nfiles + 1))
done <"$tmp/files-slurm"
[ "$nfiles" -gt 1 ] || fail "merged dataset has $nfiles files"
say "merged datasets identical: $nfiles files ($(du -sh "$tmp/slurm/dataset" | cut -f1)), $(tr '\n' ' ' <"$tmp/files-slurm" | cut -c1-120)"

# --- bad input and faults: clear errors, nothing written or lost ---
expect_error() { # expect_error WHAT PATTERN COMMAND...: fails with a message matching PATTERN
    local what=$1 pattern=$2
    shift 2
    local out
    if out=$("$@" 2>&1); then fail "$what: succeeded"; fi
    grep -Eq "$pattern" <<<"$out" || fail "$what: error does not match '$pattern': $out"
    say "$what: $(tail -n 1 <<<"$out" | cut -c1-160)"
}
bad="$tmp/bad"
expect_error "auto without Slurm or Kubernetes" 'SLURM_ARRAY_TASK_ID.*JOB_COMPLETION_INDEX' \
    env -u SLURM_ARRAY_TASK_ID -u JOB_COMPLETION_INDEX "$SSGRASP" collect --shard auto/4 --out "$bad" "${args[@]}"
expect_error "an index out of range" 'SLURM_ARRAY_TASK_ID=4' \
    env SLURM_ARRAY_TASK_ID=4 "$SSGRASP" collect --shard auto/4 --out "$bad" "${args[@]}"
expect_error "a partial array" 'SLURM_ARRAY_TASK_COUNT=1' \
    env SLURM_ARRAY_TASK_ID=2 SLURM_ARRAY_TASK_MIN=2 SLURM_ARRAY_TASK_COUNT=1 \
    "$SSGRASP" collect --shard auto/4 --out "$bad" "${args[@]}"
[ ! -e "$bad" ] || fail "a refused collect left $bad"
# The controller stopped: submit.sh fails, saying nothing was queued, and the data stays.
ctld=$(cat "$tmp/slurmctld.pid")
kill "$ctld"
for _ in $(seq 40); do
    kill -0 "$ctld" 2>/dev/null || break
    sleep 0.25
done
expect_error "an unreachable controller" 'Unable to contact slurm controller' \
    timeout 120 "$repo/deploy/slurm/submit.sh" 4 "$tmp/slurm2" "${args[@]}"
[ -z "$(ls -A "$tmp/slurm2")" ] || fail "submit.sh with no controller wrote into $tmp/slurm2"
cmp -s "$tmp/slurm/dataset/manifest.json" "$tmp/hand/dataset/manifest.json" || fail "dataset changed"
say "passed"
