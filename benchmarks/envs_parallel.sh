#!/usr/bin/env bash
# Env-only benchmark of every task, one process per task: the compiles run in parallel on the host's
# cores, then (after a barrier) a file lock times one process at a time, with no compile running.
#   benchmarks/envs_parallel.sh [LOGDIR] [-- extra args for benchmarks.envs, e.g. --widths 1 1024 --steps 200]
# Environment: TASKS="ant-speed hopper-speed" picks tasks (default: all); BENCH_LOCK=FILE shares the timing
# lock with other benchmark processes on the same device (e.g. benchmarks.steps_per_sec --lock FILE).
set -uo pipefail
logdir=${1:-/tmp/env-bench-logs}; shift || true
[ "${1:-}" = "--" ] && shift
mkdir -p "$logdir"
lock=${BENCH_LOCK:-$(mktemp)}
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # several processes share the accelerator's memory
# the marked line only: an import may print to stdout, even after Python's own output (mujoco: "Failed to
# import mujoco_warp ...")
tasks=${TASKS:-$(python3 -c "import envs_mjx; print('TASKS:', ' '.join(envs_mjx.names()))" 2>/dev/null | sed -n 's/^TASKS: //p')}
# Every process compiles all its programs, then waits at the barrier until all have: timing starts only once
# no compile is left to load the host (MJX at these widths is bound by launch latency, which host load slows).
barrier=$(mktemp -d)
n=$(echo $tasks | wc -w)
pids=()
for task in $tasks; do
  python3 -m benchmarks.envs --envs "$task" --lock "$lock" --barrier "$barrier:$n" "$@" > "$logdir/$task.log" 2>&1 &
  pids+=($!)
done
rc=0
for pid in "${pids[@]}"; do wait "$pid" || rc=1; done
grep -h -v -i "warp\|warn" "$logdir"/*.log | grep -E "^[a-z0-9-]+ +[0-9]+ " | sort
exit $rc
