#!/bin/bash
# scripts/slurm-local brings up a real one-node Slurm cluster: lungplan (config-reference) submitted
# with sbatch runs on it, a job that fails is accounted as failed with its exit code, `sacct -c`
# reads both from the job log, and `stop` leaves no daemon behind.
# Usage: tests/slurm/check.sh BIN_DIR WORK_DIR   (exit 77: skipped, Slurm cannot be had here)
set -euo pipefail
bin=$1
work=$2
root=$(cd "$(dirname "$0")/../.." && pwd)
rm -rf "$work"
mkdir -p "$work"
export LUNGPLAN_SLURM_DIR=$work/cluster
if ! command -v slurmctld >/dev/null && [ "$(id -u)" != 0 ]; then
  echo "SKIP: Slurm is not installed and installing it needs root" >&2
  exit 77
fi
fail() {
  echo "FAIL: $*" >&2
  "$root/scripts/slurm-local" stop >/dev/null 2>&1 || true
  exit 1
}
"$root/scripts/slurm-local" start || fail "the cluster did not start"
eval "$("$root/scripts/slurm-local" env)"
"$root/scripts/slurm-local" status | grep -q idle || fail "the node is not idle"

ok=$(sbatch --parsable --mem=200M -t 2 -o "$work/ok-%j.out" --wrap "'$bin/lungplan' config-reference")
bad=$(sbatch --parsable --mem=200M -t 2 -o "$work/bad-%j.out" --wrap "'$bin/lungplan-plan' --config '$work/none.yaml'")
for _ in $(seq 120); do
  [ -z "$(squeue -h -j "$ok,$bad" -o %i 2>/dev/null)" ] && break
  sleep 0.5
done
[ -z "$(squeue -h -j "$ok,$bad" -o %i 2>/dev/null)" ] || fail "the jobs did not finish in 60 s"

grep -q "planner.time_limit" "$work/ok-$ok.out" || fail "job $ok printed no config reference: $(head -3 "$work/ok-$ok.out")"
grep -q "none.yaml" "$work/bad-$bad.out" || fail "job $bad did not name the missing config"
state() { sacct -c -n -X -j "$1" -o State%20,ExitCode | awk '{print $1, $2}'; }
[ "$(state "$ok")" = "COMPLETED 0:0" ] || fail "job $ok is '$(state "$ok")' in sacct, not COMPLETED 0:0"
[ "$(state "$bad")" = "FAILED 2:0" ] || fail "job $bad is '$(state "$bad")' in sacct, not FAILED 2:0"

"$root/scripts/slurm-local" stop >/dev/null
for pid_file in "$LUNGPLAN_SLURM_DIR"/{slurmctld,slurmd,munged}.pid; do
  [ ! -e "$pid_file" ] || fail "$pid_file is left after stop"
done
if "$root/scripts/slurm-local" status >/dev/null 2>&1; then fail "the cluster still answers after stop"; fi
echo "slurm-local: jobs $ok (completed) and $bad (failed, exit 2) accounted; cluster stopped"
