#!/usr/bin/env bash
# A real Slurm run of `vidm batch` (issue 13), as root: installs Slurm and munge from Debian's packages
# when absent, starts a one-node cluster on localhost (munged, slurmctld, slurmd; config, state and logs
# in a temporary folder, ports 16817/16818), and submits docs/datasets.md's array-job script (section
# "Datasets: `vidm batch`") changed only in its paths and in running the temporal inpainter instead of
# VIDM weights: 3 shards over a manifest of 6 synthetic clips. One task is cancelled part way (after
# its first clip, during its second), the others finish; every finished clip's outputs and each shard's
# summary are checked, no file is left half-written, and the cancelled task, requeued, skips its
# finished clip and completes the other.
#
# No GPU here: the script's `#SBATCH --gres=gpu:1` line stays in the script, and sbatch is given
# `--gres=none` on its command line (which overrides a script's directive), since this cluster defines
# no GRES at all. `--array=0-2` on the command line likewise replaces the script's 16 shards with 3.
#
# Usage: tools/slurm-check.sh [path/to/vidm]   (default target/release/vidm). The daemons are stopped
# and the folder removed on every exit (VIDM_SLURM_KEEP=1 keeps the folder).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
VIDM=$(realpath "${1:-$ROOT/target/release/vidm}")
[ -x "$VIDM" ] || { echo "slurm-check: no vidm binary at $VIDM (cargo build --release first)" >&2; exit 1; }
STARTED=$SECONDS
log() { printf 'slurm-check [%3ds]: %s\n' $((SECONDS - STARTED)) "$*"; }
fail() { log "FAILED: $*"; exit 1; }

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends slurmctld slurmd slurm-client munge
fi

T=$(mktemp -d /tmp/vidm-slurm.XXXXXX)
PIDS=()
cleanup() {
  local status=$?
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${PIDS[@]}"; do
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null || true
  done
  if [ "$status" -ne 0 ]; then
    for f in "$T"/*.log "$T"/logs/shard-*; do [ -f "$f" ] && { echo "--- $f (last lines)"; tail -n 20 "$f"; }; done
  fi
  [ "${VIDM_SLURM_KEEP:-0}" = 1 ] && echo "slurm-check: kept $T" || rm -rf "$T"
  exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# --- the cluster -------------------------------------------------------------------------------------
mkdir -p "$T/munge" "$T/state" "$T/spool" "$T/logs"
chmod 700 "$T/munge"
head -c 1024 /dev/urandom >"$T/munge/munge.key"
chmod 400 "$T/munge/munge.key"
SOCKET="$T/munge/munge.socket"
munged --foreground --force --key-file="$T/munge/munge.key" --socket="$SOCKET" --pid-file="$T/munge/munged.pid" \
  --seed-file="$T/munge/munged.seed" --log-file="$T/munged.log" 2>"$T/logs/munged.out" &
PIDS+=($!)

HOST=$(hostname -s)
CPUS=$(nproc)
export SLURM_CONF="$T/slurm.conf"
cat >"$SLURM_CONF" <<CONF
ClusterName=vidmci
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
# cred_expire: also how long a requeued job waits before it may start again (default 120 s).
AuthInfo=socket=$SOCKET,cred_expire=10
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
ReturnToService=2
KillWait=2
MinJobAge=600
MailProg=/bin/true
NodeName=vidmci NodeHostname=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS State=UNKNOWN
PartitionName=ci Nodes=vidmci Default=YES MaxTime=INFINITE State=UP
CONF
for _ in $(seq 50); do [ -S "$SOCKET" ] && break; sleep 0.1; done
[ -S "$SOCKET" ] || fail "munged did not start"
slurmctld -D -i -f "$SLURM_CONF" >"$T/logs/slurmctld.out" 2>&1 &
PIDS+=($!)
slurmd -D -N vidmci -f "$SLURM_CONF" >"$T/logs/slurmd.out" 2>&1 &
PIDS+=($!)
state=""
for _ in $(seq 120); do
  state=$(sinfo -h -n vidmci -o %T 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 0.5
done
[ "$state" = idle ] || { sinfo -R || true; fail "node vidmci is '${state:-unreachable}', not idle"; }
log "cluster up: $(sinfo -h -o '%P %D node(s) %c CPUs %T') (Slurm $(sinfo -V | cut -d' ' -f2), munge socket $SOCKET)"

# --- 6 synthetic clips and their manifest -------------------------------------------------------------
# Clip 4 (shard 1's second, the one cancelled part way) is the longest, so the cancel lands inside it.
export PATH="$(dirname "$VIDM"):$PATH"
: >"$T/clips.txt"
for k in 0 1 2 3 4 5; do
  frames=8
  [ "$k" = 4 ] && frames=240
  vidm demo --out "$T/synth/clip$k" --frames "$frames" --scene-seed "$k" --inpainter temporal --size 64 >/dev/null 2>&1 \
    || fail "vidm demo could not write clip $k"
  printf 'synth/clip%s/raw\tsynth/clip%s/masks\tclip%s\n' "$k" "$k" "$k" >>"$T/clips.txt"
done
frames_of() { [ "$1" = clip4 ] && echo 240 || echo 8; }
log "6 clips written (8 frames each, clip4 240), manifest $T/clips.txt"

# --- docs/datasets.md's job script ------------------------------------------------------------------------
awk '/^Slurm array job/ { found = 1 } found && /^```sh$/ { inside = 1; next } inside && /^```$/ { exit } inside { print }' \
  "$ROOT/docs/datasets.md" >"$T/readme-job.sh"
grep -q '^#SBATCH --array=' "$T/readme-job.sh" || fail "no Slurm array-job script found in docs/datasets.md"
sed -e "s|--manifest clips.txt|--manifest $T/clips.txt|" -e "s|--out /data/factored|--out $T/factored|" \
  -e "s|--weights nohands_weights.ckpt|--inpainter temporal --size 64|" "$T/readme-job.sh" >"$T/job.sh"
# Undoing the three replacements gives docs/datasets.md's script back: nothing else changed.
sed -e "s|--manifest $T/clips.txt|--manifest clips.txt|" -e "s|--out $T/factored|--out /data/factored|" \
  -e "s|--inpainter temporal --size 64|--weights nohands_weights.ckpt|" "$T/job.sh" | cmp -s - "$T/readme-job.sh" \
  && ! cmp -s "$T/job.sh" "$T/readme-job.sh" || fail "docs/datasets.md's script did not take the three replacements (manifest, --out, inpainter)"
log "job script: docs/datasets.md's, with the manifest, --out and the inpainter replaced:"
diff "$T/readme-job.sh" "$T/job.sh" | sed 's/^/    /' || true
# The script's own `--gres=gpu:1` is refused here (no GRES): that is the line --gres=none overrides.
if sbatch --test-only --array=0-2 "$T/job.sh" >"$T/logs/gres-test.out" 2>&1; then
  fail "sbatch accepted --gres=gpu:1 on a cluster without GPUs"
fi
log "the script as it is, on this GPU-less cluster: $(head -1 "$T/logs/gres-test.out")"
SBATCH=(sbatch --parsable --array=0-2 --gres=none --chdir="$T" --output="$T/logs/shard-%a.out" --job-name=vidm-batch)

OUT="$T/factored"
task_state() { scontrol show job "$1" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -1 | cut -d= -f2; }
finished() { [ -f "$OUT/$1/points.csv" ]; }

# --- run 1: three shards; shard 1 cancelled after its first clip, during its second --------------------
JOB=$("${SBATCH[@]}" "$T/job.sh")
log "submitted job $JOB: array 0-2 (sbatch ${SBATCH[*]:2} job.sh); $(scontrol show job "$JOB" | grep -o 'TresPerNode=[^ ]*' | head -1 || echo 'no TresPerNode: no GRES requested')"
cancelled=""
for _ in $(seq 3000); do
  if finished clip1 && ! finished clip4 && [ -d "$OUT/clip4" ]; then
    scancel "${JOB}_1"
    cancelled=yes
    log "cancelled task ${JOB}_1 with clip1 finished and clip4 under way ($(find "$OUT/clip4" -type f | wc -l) files of clip4 written)"
    break
  fi
  finished clip4 && break
  sleep 0.05
done
[ -n "$cancelled" ] || fail "task 1 finished clip4 before it could be cancelled part way"
for _ in $(seq 600); do
  [ -z "$(squeue -h -j "$JOB" 2>/dev/null)" ] && break
  sleep 0.5
done
[ -z "$(squeue -h -j "$JOB")" ] || fail "job $JOB still queued: $(squeue -j "$JOB")"
for i in 0 1 2; do
  log "task ${JOB}_$i: $(task_state "${JOB}_$i")"
done
[ "$(task_state "${JOB}_0")" = COMPLETED ] && [ "$(task_state "${JOB}_2")" = COMPLETED ] || fail "tasks 0 and 2 did not complete"
[ "$(task_state "${JOB}_1")" = CANCELLED ] || fail "task 1 is not CANCELLED"

# Every PNG under OUT is whole (ends with the IEND chunk); a cancelled write leaves at most a
# `.partial` temporary, never a truncated PNG under a final name.
check_whole_pngs() {
  local bad=0
  while IFS= read -r -d '' f; do
    [ "$(tail -c 8 "$f" | od -An -tx1 | tr -d ' \n')" = 49454e44ae426082 ] || { echo "truncated: $f"; bad=1; }
  done < <(find "$OUT" -name '*.png' -print0)
  return $bad
}
# A finished clip has every frame's env, agent, mask and grid, and one points.csv row per frame.
check_clip() {
  local clip=$1 n
  n=$(frames_of "$clip")
  finished "$clip" || fail "$clip has no points.csv"
  for sub in env agent mask grid; do
    [ "$(find "$OUT/$clip/$sub" -name '*.png' | wc -l)" = "$n" ] || fail "$clip/$sub does not hold $n frames"
  done
  [ "$(wc -l <"$OUT/$clip/points.csv")" = $((n + 1)) ] || fail "$clip/points.csv does not hold $n rows"
  head -1 "$OUT/$clip/points.csv" | grep -q '^frame,x,y,inpainter,context$' || fail "$clip/points.csv header"
}
# Shard I's summary lists these clips as done and skipped (JSON arrays, as serde writes them).
check_summary() {
  local shard=$1 done=$2 skipped=$3 flat
  flat=$(tr -d ' \n' <"$OUT/batch-shard-$shard-of-3.json")
  for want in "\"shard\":\"$shard/3\"" "\"done\":[$done]" "\"skipped\":[$skipped]" '"failed":[]'; do
    case "$flat" in *"$want"*) ;; *) fail "batch-shard-$shard-of-3.json: no $want in $flat" ;; esac
  done
}
check_whole_pngs || fail "a PNG was left half-written"
for clip in clip0 clip1 clip2 clip3 clip5; do check_clip "$clip"; done
finished clip4 && fail "clip4 finished although its task was cancelled"
check_summary 0 '"clip0","clip3"' ''
check_summary 2 '"clip2","clip5"' ''
[ -f "$OUT/batch-shard-1-of-3.json" ] && fail "the cancelled shard wrote a summary"
log "run 1: clips 0, 1, 2, 3, 5 complete; clip4 unfinished with $(find "$OUT/clip4" -type f -name '*.png' | wc -l) whole PNGs and $(find "$OUT" -name '*.partial' | wc -l) .partial temporaries; shard 0 and 2 summaries right"

# --- run 2: the cancelled task requeued resumes its shard -------------------------------------------
before=$(find "$OUT/clip1" -type f -printf '%P %s %T@\n' | sort)
scontrol requeue "${JOB}_1"
log "requeued task ${JOB}_1"
for _ in $(seq 600); do
  s=$(task_state "${JOB}_1")
  case "$s" in COMPLETED | FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY) break ;; esac
  sleep 0.5
done
log "task ${JOB}_1 after the requeue: $(task_state "${JOB}_1")"
[ "$(task_state "${JOB}_1")" = COMPLETED ] || fail "the requeued task did not complete"
[ "$(find "$OUT/clip1" -type f -printf '%P %s %T@\n' | sort)" = "$before" ] || fail "clip1 was redone"
check_summary 1 '"clip4"' '"clip1"'
for clip in clip0 clip1 clip2 clip3 clip4 clip5; do check_clip "$clip"; done
check_whole_pngs || fail "a PNG was left half-written"
[ -z "$(find "$OUT" -name '*.partial')" ] || fail ".partial files left: $(find "$OUT" -name '*.partial')"
grep -h 'shard 1/3:' "$T/logs/shard-1.out" | tail -1 | sed 's/^/    /'
log "run 2: clip1 skipped (its files untouched), clip4 done; all 6 clips complete, no partial files"
log "PASSED in $((SECONDS - STARTED)) s"
