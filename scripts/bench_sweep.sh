#!/usr/bin/env bash
# The CPU sweep of Tables 1-2: the three core Table 1 rows on every task first,
# then DiT x2 (the rest of Table 1) on every task, then the Table 2 rows, and LeRobot's diffusion
# last: its ResNet-18 trunk makes a cell several times costlier on 2 cores than any other row's.
# Resumable: finished cells are skipped.
# Run it from a clean checkout (e.g. `git worktree add --detach ../sweep HEAD`) so that editing this
# one does not change the code a running sweep imports.
#   nohup bash scripts/bench_sweep.sh [extra bench-run options, e.g. --seeds 2,3] > sweep.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
# The checkout's own venv (set up on first use, as scripts/test.sh does): its editable install is
# what lerobot-train and lerobot-eval import, `lerobot_codig` and `policies/` (as
# lerobot_policy_codig) both from this checkout. PYTHONPATH could not do that: `policies/` only
# gets its import name from the install.
source scripts/setup_env.sh
PYTHON="$CODIG_PYTHON"
# No --tasks: every stage runs on bench.TASKS (the default), so no stage can miss a task.
"$PYTHON" -m lerobot_codig.bench run --scale cpu "$@" --rows mm,codig,dit
"$PYTHON" -m lerobot_codig.bench run --scale cpu "$@" --rows dit_x2
"$PYTHON" -m lerobot_codig.bench run --scale cpu "$@" --rows codig_m100,dit_x2_pt,codig_m10,dit_v50
"$PYTHON" -m lerobot_codig.bench run --scale cpu "$@" --rows diffusion
