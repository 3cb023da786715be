"""Small real LeRobot datasets and an in-process training loop that mirrors lerobot-train."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset, resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors

VENV_BIN = Path(sys.executable).parent
OFFLINE_ENV = {"HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "WANDB_MODE": "disabled"}


def write_dataset(
    root: Path,
    episodes: int,
    frames: int = 24,
    camera: bool = False,
    action_dim: int = 4,
    state_dim: int = 4,
    action_offset: float = 0.0,
    seed: int = 0,
    repo_id: str = "local/tiny",
) -> LeRobotDataset:
    """A LeRobotDataset v3 with smooth state/action trajectories (and a video camera if asked).

    ``action_offset`` shifts the actions, so two datasets can have different statistics.
    """
    features = {
        "observation.state": {
            "dtype": "float32",
            "shape": (state_dim,),
            "names": [f"s{i}" for i in range(state_dim)],
        },
        "action": {"dtype": "float32", "shape": (action_dim,), "names": [f"a{i}" for i in range(action_dim)]},
    }
    if camera:
        features["observation.image"] = {
            "dtype": "video",
            "shape": (32, 32, 3),
            "names": ["height", "width", "channels"],
        }
    dataset = LeRobotDataset.create(repo_id=repo_id, fps=10, features=features, root=root, use_videos=True)
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        phase = rng.uniform(0, 2 * np.pi, size=max(state_dim, action_dim))
        for step in range(frames):
            angle = phase + 0.2 * step
            frame = {
                "observation.state": np.sin(angle[:state_dim]).astype(np.float32),
                "action": (0.5 * np.cos(angle[:action_dim]) + action_offset).astype(np.float32),
                "task": "close the box",
            }
            if camera:
                frame["observation.image"] = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return dataset


def load_for_policy(root: Path, config, repo_id: str = "local/tiny") -> LeRobotDataset:
    meta_dataset = LeRobotDataset(repo_id, root=root)
    delta_timestamps = resolve_delta_timestamps(config, meta_dataset.meta)
    return LeRobotDataset(repo_id, root=root, delta_timestamps=delta_timestamps)


def build(config, dataset: LeRobotDataset):
    """Policy and processors exactly as lerobot-train builds them."""
    policy = make_policy(config, ds_meta=dataset.meta)
    preprocessor, postprocessor = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
    return policy, preprocessor, postprocessor


def train_steps(policy, preprocessor, dataset, steps: int, batch_size: int = 8, seed: int = 0):
    """A few optimiser steps as lerobot-train does them; returns the optimizer and the losses."""
    torch.manual_seed(seed)
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-3)
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=batch_size, shuffle=True, generator=torch.Generator().manual_seed(seed)
    )
    losses = []
    policy.train()
    iterator = iter(loader)
    for _ in range(steps):
        try:
            batch = next(iterator)
        except StopIteration:
            iterator = iter(loader)
            batch = next(iterator)
        loss, _ = policy.forward(preprocessor(batch))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    return optimizer, losses


def save_checkpoint(policy, preprocessor, postprocessor, folder: Path) -> Path:
    policy.save_pretrained(folder)
    preprocessor.save_pretrained(folder)
    postprocessor.save_pretrained(folder)
    return folder


def run_cli(args: list[str], cwd: Path, extra_env: dict[str, str] | None = None, timeout: int = 600):
    """Run a console script of this venv (lerobot-train, lerobot-eval, ...) as a user would."""
    env = {**os.environ, **OFFLINE_ENV, **(extra_env or {})}
    command = [str(VENV_BIN / args[0]), *args[1:]]
    result = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if result.returncode != 0:
        raise AssertionError(
            f"{' '.join(command)} failed ({result.returncode}):\n{result.stdout[-4000:]}\n{result.stderr[-8000:]}"
        )
    return result


def write_hub_cache(cache: Path, repo_id: str, folder: Path, commit: str = "0" * 40) -> None:
    """Lay a checkpoint folder out as huggingface_hub's cache does (refs/main -> snapshots/<commit>)."""
    repo = cache / f"models--{repo_id.replace('/', '--')}"
    snapshot = repo / "snapshots" / commit
    snapshot.mkdir(parents=True)
    for file in folder.iterdir():
        if file.is_file():
            (snapshot / file.name).write_bytes(file.read_bytes())
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(commit)
