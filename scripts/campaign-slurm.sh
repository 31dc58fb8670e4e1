#!/usr/bin/env bash
# Runs a cbfly Monte-Carlo campaign on a Slurm cluster (docs/scale-out.md): a job array of N
# tasks, task I flying shard I/N of the campaign (`cbfly-sim campaign FILE --shard I/N`), then
# one merge job, started only when every shard has succeeded, that writes the campaign's
# results exactly as an unsharded run would.
#
#   scripts/campaign-slurm.sh FILE.toml N [--out DIR] [--cpus-per-task C] [--wait] [--sim PATH]
#
# DIR (default out/campaign-<file name without .toml>) receives:
#   DIR/jobs/shard.sbatch, DIR/jobs/merge.sbatch   the two batch scripts submitted; either can
#                                                  be submitted again by hand (one failed shard:
#                                                  `sbatch --array=I DIR/jobs/shard.sbatch`)
#   DIR/shards/I/flights.json                      shard I's flights
#   DIR/logs/shard-I.log, DIR/logs/merge.log       each job's stdout and stderr
#   DIR/results.json, DIR/flights.json, DIR/worst/, DIR/histograms.png   the merge's outputs
#
# Each array task has C CPUs (--cpus-per-task, default 1) and flies its shard with --jobs C.
# The binary is --sim PATH, else $CBFLY_SIM, else target/release/cbfly-sim of this checkout; it,
# FILE and DIR must be at the same paths on every compute node (a shared filesystem). Slurm's
# own environment variables choose the partition, account and time limit
# (SBATCH_PARTITION, SBATCH_ACCOUNT, SBATCH_TIMELIMIT, ...); SLURM_CONF chooses the cluster.
#
# Prints the two job ids on stdout (`shards_job_id=...`, `merge_job_id=...`); notes go to
# stderr. Exit status without --wait: 0 when both jobs were submitted. With --wait it returns
# when the merge job has ended:
#   0  the campaign finished and found nothing;
#   3  the campaign finished and found something (a collision, a non-finite state, a
#      firmware refusal, a flight stopped early): the outputs are written and say what;
#   1  a shard or the merge failed, or the merge was cancelled because a shard failed (the
#      failed shards are listed);
#   2  bad arguments.
# A shard that finds something exits 3 in cbfly-sim; its batch script reports that and exits 0,
# so that Slurm's afterok dependency still starts the merge, which finds it again in the
# merged flights and exits 3.
set -euo pipefail

repo="$(cd "$(dirname "$0")/.." && pwd)"

usage() {
    [ "$#" -eq 0 ] || echo "campaign-slurm.sh: $*" >&2
    echo "usage: $0 FILE.toml N [--out DIR] [--cpus-per-task C] [--wait] [--sim PATH]" >&2
    exit 2
}

note() {
    echo "campaign-slurm.sh: $*" >&2
}

# An absolute path for $1 (which need not exist yet).
absolute() {
    case "$1" in
    /*) echo "$1" ;;
    *) echo "$PWD/$1" ;;
    esac
}

is_count() {
    [[ "$1" =~ ^[1-9][0-9]*$ ]]
}

file=""
shards=""
out=""
cpus=1
wait=0
sim="${CBFLY_SIM:-$repo/target/release/cbfly-sim}"
positional=()
while [ "$#" -gt 0 ]; do
    case "$1" in
    --out)
        [ "$#" -ge 2 ] || usage "--out needs a directory"
        out="$2"
        shift 2
        ;;
    --cpus-per-task)
        [ "$#" -ge 2 ] || usage "--cpus-per-task needs a count"
        is_count "$2" || usage "--cpus-per-task must be a positive integer, not '$2'"
        cpus="$2"
        shift 2
        ;;
    --sim)
        [ "$#" -ge 2 ] || usage "--sim needs a path"
        sim="$2"
        shift 2
        ;;
    --wait)
        wait=1
        shift
        ;;
    -h | --help) usage ;;
    -*) usage "unknown option '$1'" ;;
    *)
        positional+=("$1")
        shift
        ;;
    esac
done
[ "${#positional[@]}" -eq 2 ] || usage "expected FILE.toml and N, got ${#positional[@]} arguments"
file="${positional[0]}"
shards="${positional[1]}"
is_count "$shards" || usage "N (the number of shards) must be a positive integer, not '$shards'"
[ -f "$file" ] || usage "campaign file '$file' not found"
file="$(absolute "$file")"
name="$(basename "$file" .toml)"
out="$(absolute "${out:-out/campaign-$name}")"
sim="$(absolute "$sim")"
[ -x "$sim" ] || usage "cbfly-sim '$sim' is not an executable (build it: cargo build --release -p cbfly-sim, or give --sim PATH)"
# The paths go into #SBATCH lines, which Slurm splits at whitespace.
for p in "$file" "$out" "$sim"; do
    [[ "$p" != *[[:space:]]* ]] || usage "paths with whitespace are not supported: '$p'"
done
command -v sbatch >/dev/null || {
    note "sbatch not found: this needs a Slurm cluster's client commands (see docs/scale-out.md)"
    exit 1
}

mkdir -p "$out/jobs" "$out/logs" "$out/shards"
last=$((shards - 1))
shard_dirs=""
for i in $(seq 0 "$last"); do
    shard_dirs+=" $out/shards/$i"
done

# Task I of the array flies shard I/N. N is written into the script rather than read from
# SLURM_ARRAY_TASK_COUNT, so that resubmitting one task (--array=I, a count of 1) flies the same
# shard.
cat >"$out/jobs/shard.sbatch" <<EOF
#!/bin/bash
#SBATCH --job-name=cbfly-$name-shards
#SBATCH --array=0-$last
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=$cpus
#SBATCH --output=$out/logs/shard-%a.log
#SBATCH --chdir=$out
# Written by scripts/campaign-slurm.sh: array task I flies shard I/$shards of $file.
set -uo pipefail
i="\${SLURM_ARRAY_TASK_ID:?not a Slurm array task}"
echo "cbfly shard: SLURM_ARRAY_JOB_ID=\${SLURM_ARRAY_JOB_ID:-?} SLURM_ARRAY_TASK_ID=\$i SLURM_ARRAY_TASK_COUNT=\${SLURM_ARRAY_TASK_COUNT:-?} shard \$i/$shards on \$(hostname -s)"
if [ "\$i" -ge $shards ]; then
    echo "cbfly shard: array task \$i is not a shard of $shards (0..$last)"
    exit 2
fi
mkdir -p "$out/shards/\$i"
# A failed shard must not leave an older run's flights for a later merge.
rm -f "$out/shards/\$i/flights.json"
"$sim" campaign "$file" --shard "\$i/$shards" --jobs $cpus --out "$out/shards/\$i"
status=\$?
case \$status in
0) echo "cbfly shard \$i/$shards: done, nothing found" ;;
3)
    echo "cbfly shard \$i/$shards: done, found something (cbfly-sim exit 3); the merge reports it"
    status=0
    ;;
*) echo "cbfly shard \$i/$shards: FAILED (cbfly-sim exit \$status)" ;;
esac
exit \$status
EOF

cat >"$out/jobs/merge.sbatch" <<EOF
#!/bin/bash
#SBATCH --job-name=cbfly-$name-merge
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --output=$out/logs/merge.log
#SBATCH --chdir=$out
# Written by scripts/campaign-slurm.sh: merges shards 0..$last of $file into $out.
set -uo pipefail
echo "cbfly merge: SLURM_JOB_ID=\${SLURM_JOB_ID:-?} $shards shards on \$(hostname -s)"
"$sim" campaign merge$shard_dirs --out "$out"
status=\$?
case \$status in
0) echo "cbfly merge: done, the campaign found nothing" ;;
3) echo "cbfly merge: done, the campaign found something (exit 3): see $out/results.json" ;;
*) echo "cbfly merge: FAILED (cbfly-sim exit \$status)" ;;
esac
exit \$status
EOF
chmod +x "$out/jobs/shard.sbatch" "$out/jobs/merge.sbatch"

# `sbatch --parsable` prints "id" or "id;cluster".
shards_job="$(sbatch --parsable --array="0-$last" "$out/jobs/shard.sbatch")"
shards_job="${shards_job%%;*}"
if ! merge_job="$(sbatch --parsable --dependency="afterok:$shards_job" --kill-on-invalid-dep=yes \
    "$out/jobs/merge.sbatch")"; then
    note "submitting the merge failed: cancelling the shards (job $shards_job)"
    scancel "$shards_job" || true
    exit 1
fi
merge_job="${merge_job%%;*}"
echo "shards_job_id=$shards_job"
echo "merge_job_id=$merge_job"
note "job $shards_job: $shards shards of $file (array 0-$last, $cpus CPUs each), logs $out/logs/shard-<i>.log"
note "job $merge_job: the merge into $out once every shard has succeeded, log $out/logs/merge.log"
[ "$wait" -eq 1 ] || exit 0

# "STATE EXIT" of job $1 (EXIT is the job's exit code, without the signal), from scontrol while
# the controller still has the job, else from the accounting (sacct); nothing if neither knows.
job_state() {
    local line state code
    if line="$(scontrol show job -o "$1" 2>/dev/null)" && [ -n "$line" ]; then
        state="$(grep -o 'JobState=[A-Z_]*' <<<"$line" | head -n 1)"
        # " ExitCode=", not a DerivedExitCode.
        code="$(grep -oE '(^| )ExitCode=[0-9]*' <<<"$line" | head -n 1)"
        code="${code# }"
        echo "${state#JobState=} ${code#ExitCode=}"
        return 0
    fi
    if line="$(sacct -n -X -P -j "$1" -o State,ExitCode 2>/dev/null | head -n 1)" && [ -n "$line" ]; then
        state="${line%%|*}"
        code="${line#*|}"
        echo "${state%% *} ${code%%:*}"
    fi
}

# The array tasks of job $1 that did not complete, one "task I: STATE exit E" a line.
failed_shards() {
    local line task state code
    if ! scontrol show job -o "$1" >/dev/null 2>&1; then
        sacct -n -X -P -j "$1" -o JobID,State,ExitCode 2>/dev/null |
            awk -F'|' '$2 !~ /^COMPLETED/ { print "  task " $1 ": " $2 " exit " $3 }' || true
        return 0
    fi
    while IFS= read -r line; do
        task="$(grep -o 'ArrayTaskId=[^ ]*' <<<"$line" | head -n 1)"
        state="$(grep -o 'JobState=[A-Z_]*' <<<"$line" | head -n 1)"
        code="$(grep -oE '(^| )ExitCode=[0-9:]*' <<<"$line" | head -n 1)"
        code="${code# }"
        [ "${state#JobState=}" = COMPLETED ] && continue
        echo "  task ${task#ArrayTaskId=}: ${state#JobState=} exit ${code#ExitCode=}"
    done < <(scontrol show job -o "$1")
}

# Poll once a second for the first minute, then every 10 s.
start=$SECONDS
while :; do
    st="$(job_state "$merge_job")"
    state="${st%% *}"
    code="${st#* }"
    case "${state:-}" in
    "") note "Slurm no longer knows job $merge_job (no scontrol record, no accounting)"; exit 1 ;;
    PENDING | RUNNING | CONFIGURING | COMPLETING | SUSPENDED | REQUEUED | REQUEUE_HOLD | \
        REQUEUE_FED | RESIZING | SIGNALING | STAGE_OUT | RESV_DEL_HOLD | STOPPED) ;;
    *) break ;;
    esac
    if [ $((SECONDS - start)) -lt 60 ]; then sleep 1; else sleep 10; fi
done
if [ "$state" = COMPLETED ] && [ "$code" = 0 ]; then
    note "finished: the campaign found nothing; results in $out/results.json"
    exit 0
fi
if [ "$code" = 3 ] && [ "$state" = FAILED ]; then
    note "finished, with findings: the campaign found a collision, a non-finite state, a firmware refusal or an early stop; see $out/results.json and $out/worst/"
    exit 3
fi
if [ "$state" = CANCELLED ]; then
    note "FAILED: the merge job $merge_job was cancelled (when a shard fails, its afterok dependency can never be met)"
else
    note "FAILED: the merge job $merge_job ended $state (exit ${code:-?}); see $out/logs/merge.log"
fi
failed="$(failed_shards "$shards_job")"
if [ -n "$failed" ]; then
    note "shards that did not complete (logs in $out/logs/shard-<i>.log):"
    echo "$failed" >&2
fi
exit 1
