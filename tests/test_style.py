"""The code follows LeRobot's style: `ruff check` and `ruff format` with the settings in pyproject.toml."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def ruff(*args: str) -> subprocess.CompletedProcess:
    if shutil.which("ruff", path=str(Path(sys.executable).parent)) is None:
        pytest.fail("ruff is not installed next to this Python. Fix: pip install -e '.[test]'.")
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args], cwd=ROOT, capture_output=True, text=True, check=False
    )


def test_ruff_lint_passes():
    result = ruff("check", "--output-format", "concise", ".")
    assert result.returncode == 0, (
        f"`ruff check .` found problems (fix: `ruff check --fix .`):\n{result.stdout}"
    )


def test_ruff_format_is_applied():
    result = ruff("format", "--check", ".")
    assert result.returncode == 0, (
        f"`ruff format --check .` would reformat (fix: `ruff format .`):\n{result.stdout}"
    )
