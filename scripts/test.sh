#!/usr/bin/env bash
# The test command: sets everything up on a fresh machine, then runs the whole suite (CPU, offline).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup_env.sh"
cd "$CODIG_ROOT"
export HF_HUB_OFFLINE=1
exec "$CODIG_PYTHON" -m pytest tests -q -p no:cacheprovider --durations=15 "$@"
