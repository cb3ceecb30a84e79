#!/usr/bin/env bash
# `just test-slurm`: deploy/slurm/workers.sbatch, unchanged, under a real single-node Slurm.
#
#  1. installs Debian's slurm-wlm and munge if missing, starts munged, slurmctld and slurmd on
#     this machine with a config written to $dir (nothing in /etc/slurm is touched);
#  2. starts a coordinator on 127.0.0.1 over a fresh store and submits a small sweep;
#  3. `sbatch --array=0-1 deploy/slurm/workers.sbatch`; once a task is training a job,
#     `scancel` of that task (Slurm's SIGTERM): the job must be given back and done by the
#     other task;
#  4. checks the store: every job done exactly once, the cancelled task's lease given back;
#  5. stops everything it started (munged only if it started it).
#
# Needs root (daemons, packages). Not part of `just test`. The release binaries must be built
# (`just build`; the recipe depends on it).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

[ "$(id -u)" = 0 ] || { echo "test-slurm needs root (it starts slurmctld, slurmd and munged)"; exit 2; }
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    echo "installing slurm-wlm and munge (Debian packages)"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >/dev/null
fi

dir=$(mktemp -d /tmp/funnel-slurm.XXXXXX)
mkdir -p "$dir/state" "$dir/spool" "$dir/work"
host=$(hostname -s)
pids=()
started_munge=0
cleanup() {
    set +e
    if [ -n "${SLURM_CONF:-}" ] && [ -f "$SLURM_CONF" ]; then
        scancel --quiet --user=root 2>/dev/null
        # let slurmd end the steps before it goes
        for _ in $(seq 30); do [ -z "$(squeue -h 2>/dev/null)" ] && break; sleep 0.5; done
    fi
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
    wait 2>/dev/null
    if [ "$started_munge" = 1 ]; then pkill -x munged; fi
    echo "logs and store kept in $dir"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; for f in "$dir"/*.log "$dir"/work/*.log; do [ -f "$f" ] && { echo "--- $f"; tail -n 30 "$f"; }; done; exit 1; }

# munge: a key (the package makes one) and the daemon
[ -s /etc/munge/munge.key ] || { mungekey --create --force; chown munge:munge /etc/munge/munge.key; }
if ! munge -n >/dev/null 2>&1; then
    mkdir -p /run/munge && chown munge:munge /run/munge
    runuser -u munge -- /usr/sbin/munged
    started_munge=1
    for _ in $(seq 50); do munge -n >/dev/null 2>&1 && break; sleep 0.1; done
fi
munge -n | unmunge >/dev/null || fail "munge does not work"

# Slurm: one node, this machine's CPUs and half its memory (a task of the script asks for 2
# CPUs: on 2 cores the second array task starts when the first ends or is cancelled)
cpus=$(nproc)
mem=$(awk '/MemTotal/ {print int($2 / 1024 / 2)}' /proc/meminfo)
cat > "$dir/slurm.conf" <<EOF
ClusterName=funnel-test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
KillWait=10
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$dir/slurm.conf
slurmctld -D -f "$SLURM_CONF" >"$dir/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >"$dir/slurmd.out" 2>&1 &
pids+=($!)
for _ in $(seq 100); do
    state=$(sinfo -h -N -o '%T' 2>/dev/null | head -1)
    [ "$state" = idle ] && break
    sleep 0.3
done
[ "$state" = idle ] || fail "the Slurm node did not come up (state '${state:-none}')"
echo "slurm up: $(sinfo -h -o '%P %D %c %T')"

# the coordinator, on loopback over a fresh store
bin=$root/target/release
(umask 077; head -c 24 /dev/urandom | od -An -tx1 | tr -d ' \n' > "$dir/token")
export FUNNEL_TOKEN_FILE=$dir/token
FUNNEL_TOKEN=$(cat "$dir/token") "$bin/coordinator" serve --db "$dir/store.db" \
    --listen 127.0.0.1:0 --addr-file "$dir/addr" 2> "$dir/coordinator.log" &
pids+=($!)
for _ in $(seq 100); do [ -s "$dir/addr" ] && break; sleep 0.1; done
[ -s "$dir/addr" ] || fail "the coordinator did not start"
export FUNNEL_COORDINATOR="http://$(cat "$dir/addr")"
export FUNNEL_TOKEN=$(cat "$dir/token")

# four jobs, each a few seconds of training and a small evaluation
cat > "$dir/sweep.toml" <<EOF
name = "slurm-test"
envs = ["point-umaze"]
methods = ["bc"]
seeds = [0, 1, 2, 3]
budget = 0.01
max_attempts = 3
lease_seconds = 30
[overrides]
eval.trials_per_group = 2
eval.in_distribution_trials = 4
EOF
sweep=$("$bin/funnel" sweep submit "$dir/sweep.toml" --id-only)
echo "sweep $sweep on $FUNNEL_COORDINATOR"

export FUNNEL_BIN=$bin FUNNEL_WORK_DIR=$dir/work
array=$(cd "$dir/work" && sbatch --parsable --array=0-1 "$root/deploy/slurm/workers.sbatch")
echo "slurm array job $array"

# a task training a job: its worker id is slurm-<array>-<task>
victim=""
for _ in $(seq 600); do
    line=$("$bin/funnel" sweep status --sweep "$sweep" --jobs 2>/dev/null | grep -E 'leased .*slurm-[0-9]+-[0-9]+ train' | head -1 || true)
    if [ -n "$line" ]; then
        victim=$(grep -oE 'slurm-[0-9]+-[0-9]+' <<<"$line" | head -1)
        job=$(awk '{print $2}' <<<"$line")
        break
    fi
    sleep 0.2
done
[ -n "$victim" ] || fail "no Slurm task was seen training a job"
task=${victim##*-}
echo "scancel ${array}_${task} while it trains job $job"
scancel "${array}_${task}"

# the rest of the array drains the sweep, then its tasks exit (--until-drained)
ended=""
for _ in $(seq 1200); do
    if "$bin/funnel" sweep status --sweep "$sweep" 2>/dev/null | head -1 | grep -q ': 4 done'; then
        ended=yes
        break
    fi
    sleep 1
done
[ -n "$ended" ] || fail "the sweep was not done within 20 minutes"
for _ in $(seq 120); do
    # an array that is over may already be unknown to squeue: that is an empty queue too
    if tasks=$(squeue -h -j "$array" -o '%i' 2>/dev/null); [ -z "$tasks" ]; then break; fi
    sleep 0.5
done
[ -z "${tasks:-}" ] || fail "array tasks still running after the sweep was done: $tasks"

q() { sqlite3 "file:$dir/store.db?mode=ro" "$1"; }
command -v sqlite3 >/dev/null || DEBIAN_FRONTEND=noninteractive apt-get install -y -q sqlite3 >/dev/null
jobs=$(q "SELECT COUNT(*) FROM jobs WHERE sweep_id = $sweep")
done_=$(q "SELECT COUNT(*) FROM jobs WHERE sweep_id = $sweep AND state = 'done'")
runs=$(q "SELECT COUNT(*) FROM runs")
dups=$(q "SELECT COUNT(*) FROM (SELECT job_id FROM runs GROUP BY job_id HAVING COUNT(*) > 1)")
given=$(q "SELECT COUNT(*) FROM leases WHERE job_id = $job AND worker_id = '$victim' AND outcome = 'given_back'")
by=$(q "SELECT worker_id FROM runs WHERE job_id = $job")
echo "store: $done_/$jobs jobs done, $runs runs, $dups duplicated; job $job given back by $victim: $given, done by $by"
[ "$jobs" = 4 ] && [ "$done_" = 4 ] && [ "$runs" = 4 ] || fail "not every job was done once"
[ "$dups" = 0 ] || fail "a job has two runs"
[ "$given" = 1 ] || fail "the cancelled task did not give its job back"
[ -n "$by" ] && [ "$by" != "$victim" ] || fail "job $job was not done by the other task"
echo "ok: deploy/slurm/workers.sbatch under Slurm $(sinfo -V | awk '{print $2}'), every job done once, the cancelled task's job given back and done by the other"
