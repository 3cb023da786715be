"""The ready-to-run configs in configs/ parse as LeRobot train configs and train as written."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import draccus
import pytest
from lerobot.configs.train import TrainPipelineConfig

import lerobot_policy_codig  # noqa: F401  (registers the policy types, as LeRobot's plugin discovery does)
from tests.lerobot_helpers import run_cli, write_dataset

CONFIGS = sorted((Path(__file__).parents[1] / "configs").glob("*.json"))


def test_there_are_configs_for_every_policy_type():
    types = {json.loads(path.read_text())["policy"]["type"] for path in CONFIGS}
    assert types == {"codig_motion", "codig_guidance", "codig_dit"}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda path: path.stem)
def test_config_parses_as_a_lerobot_train_config(path):
    config = draccus.parse(
        config_class=TrainPipelineConfig, config_path=str(path), args=["--policy.device=cpu"]
    )
    expected = json.loads(path.read_text())
    assert config.policy.type == expected["policy"]["type"]
    assert config.steps == expected["steps"] and config.batch_size == expected["batch_size"]
    for key, value in expected["policy"].items():
        if key not in ("type", "device"):
            assert getattr(config.policy, key) == (tuple(value) if isinstance(value, list) else value), key


@pytest.mark.slow
def test_motion_config_trains_with_lerobot_train(tmp_path):
    write_dataset(tmp_path / "motion", episodes=2)
    run_cli(
        [
            "lerobot-train",
            f"--config_path={CONFIGS[[p.stem for p in CONFIGS].index('codig_motion_metaworld')]}",
            "--dataset.repo_id=local/motion",
            f"--dataset.root={tmp_path / 'motion'}",
            f"--output_dir={tmp_path / 'out'}",
            "--steps=2",
            "--batch_size=4",
            "--save_freq=2",
            "--policy.dit_hidden_dim=32",
            "--policy.dit_depth=1",
            "--policy.dit_num_heads=2",
        ],
        cwd=tmp_path,
    )
    saved = json.loads((tmp_path / "out/checkpoints/last/pretrained_model/config.json").read_text())
    assert saved["type"] == "codig_motion" and saved["horizon"] == 16 and saved["n_action_steps"] == 8


def test_pyproject_installs_every_package_folder():
    """`policies/` is installed as `lerobot_policy_codig` through an explicit package list, so a new
    sub-package left out of it would still import in the editable install yet be missing from a wheel."""
    root = Path(__file__).parents[1]
    setuptools_table = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = setuptools_table["package-dir"]
    on_disk = {
        ".".join((name, *init.parent.relative_to(root / folder).parts))
        for name, folder in folders.items()
        for init in (root / folder).rglob("__init__.py")
    }
    assert folders == {"lerobot_codig": "lerobot_codig", "lerobot_policy_codig": "policies"}
    assert sorted(setuptools_table["packages"]) == sorted(on_disk), "update [tool.setuptools] packages"
