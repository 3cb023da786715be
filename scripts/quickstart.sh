#!/usr/bin/env bash
# The main job: sets everything up on a fresh machine, then runs the whole CoDiG workflow
# (collect demos, train the motion prior, the guidance model and the DiT baseline, evaluate).
# Extra arguments go to `python -m lerobot_codig.quickstart` (e.g. --quick, --output DIR, --fresh).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup_env.sh"
cd "$CODIG_ROOT"
export HF_HUB_OFFLINE="${HF_HUB_OFFLINE:-1}"
exec "$CODIG_PYTHON" -m lerobot_codig.quickstart "$@"
