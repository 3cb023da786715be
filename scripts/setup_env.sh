#!/usr/bin/env bash
# Sets up everything lerobot-codig needs on a fresh machine, idempotently:
#   - a Python >= 3.12 (LeRobot 0.6 needs it), found on PATH or under pyenv;
#   - the system FFmpeg libraries LeRobot's video decoding (torchcodec) loads;
#   - a virtual environment (.venv, or $CODIG_VENV) with this project and its test extra.
# Source it (`source scripts/setup_env.sh`); it exports CODIG_PYTHON, the venv's python.
set -euo pipefail

CODIG_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CODIG_VENV="${CODIG_VENV:-$CODIG_ROOT/.venv}"

python_ok() { "$1" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1; }

find_python() {
  local candidate
  for candidate in python3.12 python3.13 python3 python; do
    if command -v "$candidate" >/dev/null 2>&1 && python_ok "$candidate"; then
      command -v "$candidate"; return 0
    fi
  done
  # pyenv installs that are not the active version (its shims refuse them).
  for candidate in "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.1[2-9]*/bin/python3; do
    if [ -x "$candidate" ] && python_ok "$candidate"; then echo "$candidate"; return 0; fi
  done
  return 1
}

ensure_ffmpeg() {
  if ldconfig -p 2>/dev/null | grep -q 'libavutil\.so'; then return 0; fi
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "[setup] installing FFmpeg shared libraries (apt-get install -y ffmpeg)"
    DEBIAN_FRONTEND=noninteractive apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q ffmpeg >/dev/null
  else
    echo "[setup] LeRobot's video decoding needs FFmpeg's shared libraries (libavutil), which are missing." >&2
    echo "[setup] Install them, then re-run:  sudo apt-get install -y ffmpeg" >&2
    exit 1
  fi
}

ensure_venv() {
  local stamp="$CODIG_VENV/.codig-installed" wanted
  wanted="$(sha256sum "$CODIG_ROOT/pyproject.toml" | cut -d' ' -f1)"
  if [ -x "$CODIG_VENV/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$wanted" ]; then return 0; fi
  if [ ! -x "$CODIG_VENV/bin/python" ]; then
    local python
    python="$(find_python)" || { echo "[setup] no Python >= 3.12 found (tried python3.12, python3.13, python3, pyenv)." >&2; exit 1; }
    echo "[setup] creating $CODIG_VENV with $python"
    "$python" -m venv "$CODIG_VENV"
  fi
  echo "[setup] installing lerobot-codig and its dependencies into $CODIG_VENV (first time: a few minutes)"
  # (this machine's pip config lists local indexes that may be absent: hide only those warnings)
  "$CODIG_VENV/bin/python" -m pip install -q -e "$CODIG_ROOT[test]" 2> >(grep -v '^WARNING: Location' >&2)
  # Fails loudly if the install did not work (both import names: policies/ is mapped by the install).
  "$CODIG_VENV/bin/python" -c 'import lerobot_codig, lerobot_policy_codig'
  echo "$wanted" > "$stamp"
}

ensure_ffmpeg
ensure_venv
export CODIG_PYTHON="$CODIG_VENV/bin/python"
export PATH="$CODIG_VENV/bin:$PATH"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
