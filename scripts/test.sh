#!/usr/bin/env bash
# The test command: sets everything up on a fresh machine, then runs the whole suite (CPU, offline).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup_env.sh"
cd "$CODIG_ROOT"
export HF_HUB_OFFLINE=1
# Most of the suite's time is starting subprocesses (lerobot-train, lerobot-eval, a simulator) on one
# core, so test files run in parallel, one worker per core (at most 4; CODIG_TEST_WORKERS=1 runs
# them in this process). A file stays in one worker: its module fixtures are built once, and the
# two-process accelerate tests, which share a rendezvous port, never overlap.
cores="$(nproc 2>/dev/null || echo 1)"
workers="${CODIG_TEST_WORKERS:-$(( cores < 4 ? cores : 4 ))}"
parallel=()
if [ "$workers" -gt 1 ]; then
  parallel=(--numprocesses="$workers" --dist=loadfile)
  # One torch thread per core in all: more would oversubscribe the cores the workers share.
  export OMP_NUM_THREADS="${OMP_NUM_THREADS:-$(( cores / workers > 1 ? cores / workers : 1 ))}"
fi
exec "$CODIG_PYTHON" -m pytest tests -q -p no:cacheprovider --durations=15 "${parallel[@]}" "$@"
