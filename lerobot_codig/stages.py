"""What the benchmark runner and the quickstart share when they drive LeRobot's console scripts.

Both run each stage (collect, ``lerobot-train``, ``lerobot-eval``) as a subprocess, offline, with
its output in a log file; this module keeps the parts that must agree between them in one place.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def bin_path(name: str) -> str:
    """The console script next to this interpreter (the venv's), else whatever ``PATH`` finds."""
    candidate = Path(sys.executable).parent / name
    return str(candidate) if candidate.exists() else name


def stage_environment() -> dict[str, str]:
    # Offline by default: no stage may download weights or datasets (a user can still override).
    return {
        **os.environ,
        "HF_HUB_OFFLINE": os.environ.get("HF_HUB_OFFLINE", "1"),
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    }


def last_checkpoint(train_output: Path) -> Path:
    """Where ``lerobot-train`` leaves the final ``pretrained_model`` of a run in ``train_output``."""
    return train_output / "checkpoints" / "last" / "pretrained_model"


def lerobot_train_command(
    policy_type: str,
    dataset: Path,
    output: Path,
    *,
    steps: int,
    batch_size: int,
    log_freq: int,
    seed: int,
    device: str,
    extra: list[str],
    save_freq: int | None = None,
) -> list[str]:
    """One ``lerobot-train`` run on a local dataset, without W&B or the Hub, saving only at the end
    unless ``save_freq`` asks for intermediate checkpoints too."""
    return [
        bin_path("lerobot-train"),
        f"--policy.type={policy_type}",
        f"--dataset.repo_id=local/{dataset.name}",
        f"--dataset.root={dataset}",
        f"--output_dir={output}",
        f"--steps={steps}",
        f"--batch_size={batch_size}",
        f"--save_freq={save_freq or steps}",
        f"--log_freq={log_freq}",
        "--num_workers=0",
        f"--seed={seed}",
        f"--policy.device={device}",
        "--policy.push_to_hub=false",
        "--wandb.enable=false",
        *extra,
    ]
