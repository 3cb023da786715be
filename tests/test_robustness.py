"""Faults and bad input, each asserting the message a user sees: corrupted checkpoints, a loss that
becomes NaN or infinite, an env whose features do not match the policy, a Hub repo id missing from an
offline cache, and seeding. The CLI cases run the real console scripts (lerobot-train, lerobot-eval)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import huggingface_hub.constants
import pytest
import torch
from lerobot.configs import PreTrainedConfig
from lerobot.policies.factory import make_policy
from lerobot.utils.random_utils import set_seed
from safetensors.torch import load_file, save_file

from lerobot_codig.envs.metaworld_fast import MetaworldFastConfig
from lerobot_policy_codig import CoDiGDiTConfig, CoDiGMotionConfig
from lerobot_policy_codig.codig_dit.modeling_codig_dit import CoDiGDiTPolicy
from lerobot_policy_codig.codig_guidance.modeling_codig_guidance import CoDiGPolicy
from lerobot_policy_codig.codig_motion.modeling_codig_motion import CoDiGMotionPolicy
from lerobot_policy_codig.common.checkpoints import CheckpointNotCachedError, CorruptCheckpointError
from lerobot_policy_codig.common.modeling_common import FeatureMismatchError, NonFiniteLossError
from tests.lerobot_helpers import (
    OFFLINE_ENV,
    VENV_BIN,
    build,
    load_for_policy,
    save_checkpoint,
    train_steps,
    write_dataset,
)
from tests.test_end_to_end import train_args
from tests.test_policies import SMALL, guidance_config, sample_batch

POLICY_CLASSES = {
    "codig_motion": CoDiGMotionPolicy,
    "codig_guidance": CoDiGPolicy,
    "codig_dit": CoDiGDiTPolicy,
}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("robust_data")
    write_dataset(root / "motion", episodes=3, seed=0)
    write_dataset(root / "visual", episodes=2, camera=True, seed=1)
    write_dataset(root / "visual_5d_state", episodes=1, camera=True, state_dim=5, seed=3)
    write_dataset(root / "visual_3d_action", episodes=1, camera=True, action_dim=3, seed=2)
    return root


@pytest.fixture(scope="module")
def checkpoints(data, tmp_path_factory) -> dict[str, Path]:
    """One trained checkpoint folder per policy type (plus two with other state/action sizes)."""
    out = tmp_path_factory.mktemp("robust_ckpt")
    folders = {}

    def train_and_save(name, config, dataset_name):
        dataset = load_for_policy(data / dataset_name, config)
        policy, pre, post = build(config, dataset)
        train_steps(policy, pre, dataset, steps=2)
        folders[name] = save_checkpoint(policy, pre, post, out / name / "pretrained_model")

    train_and_save("codig_motion", CoDiGMotionConfig(**SMALL), "motion")
    train_and_save("codig_guidance", guidance_config(folders["codig_motion"]), "visual")
    train_and_save("codig_dit", CoDiGDiTConfig(**SMALL), "visual")
    train_and_save("dit_5d_state", CoDiGDiTConfig(**SMALL), "visual_5d_state")
    train_and_save("dit_3d_action", CoDiGDiTConfig(**SMALL), "visual_3d_action")
    return folders


def run(args: list[str], cwd: Path, timeout: int = 300, **env) -> subprocess.CompletedProcess:
    """A console script of this venv, offline; returns whatever happened (the caller asserts)."""
    import os

    full_env = {**os.environ, **OFFLINE_ENV, **env}
    return subprocess.run(
        [str(VENV_BIN / args[0]), *args[1:]],
        cwd=cwd,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


# --- corrupted checkpoints ---------------------------------------------------------------------


def corrupt(folder: Path, destination: Path, how: str) -> Path:
    shutil.copytree(folder, destination)
    weights = destination / "model.safetensors"
    raw = weights.read_bytes()
    if how == "truncated":
        weights.write_bytes(raw[: len(raw) // 2])
    elif how == "garbled_header":
        weights.write_bytes(b"\xff" * 16 + raw[16:])
    elif how == "empty":
        weights.write_bytes(b"")
    elif how == "nan":
        tensors = load_file(weights)
        name = next(key for key, value in tensors.items() if value.is_floating_point() and value.numel() > 1)
        tensors[name] = torch.full_like(tensors[name], float("nan"))
        save_file(tensors, weights)
    elif how == "missing_tensors":
        tensors = load_file(weights)
        save_file({key: value for key, value in tensors.items() if ".blocks." not in key}, weights)
    return destination


@pytest.mark.parametrize("policy_type", ["codig_motion", "codig_guidance", "codig_dit"])
@pytest.mark.parametrize("how", ["truncated", "garbled_header", "empty"])
def test_unreadable_checkpoint_names_the_file(checkpoints, tmp_path, policy_type, how):
    broken = corrupt(checkpoints[policy_type], tmp_path / "broken", how)
    with pytest.raises(
        CorruptCheckpointError,
        match=rf"weights file {broken}/model.safetensors is unreadable \(truncated or corrupted\?\)",
    ):
        POLICY_CLASSES[policy_type].from_pretrained(broken)


def test_nan_or_missing_weights_name_the_file(checkpoints, tmp_path):
    nan = corrupt(checkpoints["codig_guidance"], tmp_path / "nan", "nan")
    with pytest.raises(
        CorruptCheckpointError, match=rf"{nan}/model.safetensors holds NaN or infinite values in 1 tensor"
    ):
        CoDiGPolicy.from_pretrained(nan)
    partial = corrupt(checkpoints["codig_dit"], tmp_path / "partial", "missing_tensors")
    with pytest.raises(
        CorruptCheckpointError,
        match=rf"{partial}/model.safetensors does not hold the weights .*missing \['model.dit.blocks",
    ):
        CoDiGDiTPolicy.from_pretrained(partial)


def test_lerobot_eval_with_a_corrupted_checkpoint_names_the_file(checkpoints, tmp_path):
    broken = corrupt(checkpoints["codig_guidance"], tmp_path / "broken", "truncated")
    result = run(
        [
            "lerobot-eval",
            f"--policy.path={broken}",
            "--env.type=metaworld_fast",
            "--env.task=box-close-v3",
            "--env.image_size=32",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        cwd=tmp_path,
    )
    assert result.returncode != 0
    assert (
        f"CorruptCheckpointError: codig_guidance policy.path={str(broken)!r}: the weights file "
        f"{broken / 'model.safetensors'} is unreadable (truncated or corrupted?)"
    ) in result.stderr
    assert not (tmp_path / "eval").exists()  # stopped before any rollout


# --- a loss that becomes NaN or infinite -------------------------------------------------------


def test_nan_in_a_batch_stops_at_that_step_with_its_statistics(data, checkpoints):
    config = guidance_config(checkpoints["codig_motion"])
    dataset = load_for_policy(data / "visual", config)
    policy, preprocessor, _ = build(config, dataset)
    train_steps(policy, preprocessor, dataset, steps=2)
    batch = sample_batch(dataset, preprocessor, count=3)
    batch["observation.state"][0, 0, :2] = float("nan")
    before = {key: value.clone() for key, value in policy.state_dict().items()}
    policy.train()
    with pytest.raises(NonFiniteLossError) as error:
        policy.forward(batch)
    message = str(error.value)
    assert "the training loss is nan at training step 3 (lerobot-train's step:3)" in message
    assert "observation.state: shape (3, 2, 4) min " in message and " nan 2 inf 0" in message
    assert "observation.image: shape (3, 2, 3, 32, 32)" in message
    assert "Parameters: all finite" in message
    for key, value in policy.state_dict().items():
        if key != "training_step":
            assert torch.equal(value, before[key]), key


def test_lerobot_train_stops_at_the_diverging_step_and_keeps_the_last_checkpoint(data, tmp_path):
    # An absurd learning rate: step 1 is fine, its update makes step 2's loss infinite.
    result = run(
        [
            *train_args(data / "motion", tmp_path / "run", steps=5),
            "--save_freq=1",
            "--policy.type=codig_motion",
            "--policy.optimizer_lr=1e20",
            "--policy.scheduler_warmup_steps=0",
            "--seed=1",
        ],
        cwd=tmp_path,
    )
    assert result.returncode != 0
    assert "NonFiniteLossError: codig_motion: the training loss is inf at training step 2" in result.stderr
    assert "Batch statistics (after normalization" in result.stderr
    assert "observation.state: shape (4, 2, 4)" in result.stderr
    checkpoints_dir = tmp_path / "run" / "checkpoints"
    assert sorted(path.name for path in checkpoints_dir.iterdir()) == ["000001", "last"]
    assert (checkpoints_dir / "last").resolve().name == "000001"
    last_good = CoDiGMotionPolicy.from_pretrained(
        checkpoints_dir / "last" / "pretrained_model"
    )  # loads, finite
    assert int(last_good.training_step) == 1


# --- env features that do not match the policy ---------------------------------------------------


def config_as_lerobot_eval_reads_it(folder: Path) -> PreTrainedConfig:
    config = PreTrainedConfig.from_pretrained(folder)
    config.pretrained_path = folder
    return config


def test_lerobot_eval_without_the_camera_fails_before_any_rollout(checkpoints, tmp_path):
    result = run(
        [
            "lerobot-eval",
            f"--policy.path={checkpoints['codig_guidance']}",
            "--env.type=metaworld_fast",
            "--env.task=box-close-v3",
            "--env.obs_type=agent_pos",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        cwd=tmp_path,
    )
    assert result.returncode != 0
    assert "FeatureMismatchError: codig_guidance checkpoint" in result.stderr
    assert "does not fit the env 'metaworld_fast' (checked before any rollout)" in result.stderr
    assert (
        "'observation.image' (VISUAL (3, 32, 32)) is missing: the policy was trained on it, and the env "
        "'metaworld_fast' provides ['observation.state']"
    ) in result.stderr
    assert "--rename_map=" in result.stderr
    assert not (tmp_path / "eval").exists()


@pytest.mark.parametrize(
    ("name", "message"),
    [
        (
            "dit_5d_state",
            r"'observation.state' has shape \(4,\) in the env 'metaworld_fast', but the policy was trained with \(5,\)",
        ),
        (
            "dit_3d_action",
            r"'action' has shape \(4,\) in the env 'metaworld_fast', but the policy outputs \(3,\)",
        ),
    ],
)
def test_env_with_another_state_or_action_size_is_rejected(checkpoints, name, message):
    env = MetaworldFastConfig(task="box-close-v3", image_size=32)
    with pytest.raises(FeatureMismatchError, match=message):
        make_policy(config_as_lerobot_eval_reads_it(checkpoints[name]), env_cfg=env)


def test_matching_env_and_renamed_camera_pass_the_check(checkpoints):
    env = MetaworldFastConfig(task="box-close-v3", image_size=96)  # another image size is fine (resized)
    policy = make_policy(config_as_lerobot_eval_reads_it(checkpoints["codig_guidance"]), env_cfg=env)
    assert isinstance(policy, CoDiGPolicy)
    with pytest.raises(FeatureMismatchError, match="'observation.image'.* is missing"):
        make_policy(
            config_as_lerobot_eval_reads_it(checkpoints["codig_dit"]),
            env_cfg=env,
            rename_map={"observation.image": "observation.images.front"},
        )


# --- a Hub repo id missing from the offline cache ------------------------------------------------


@pytest.fixture
def empty_offline_cache(tmp_path, monkeypatch):
    cache = tmp_path / "hub"
    cache.mkdir()
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    return cache


@pytest.mark.parametrize("policy_class", [CoDiGPolicy, CoDiGMotionPolicy, CoDiGDiTPolicy])
def test_from_pretrained_repo_id_missing_offline_says_how_to_fix_it(empty_offline_cache, policy_class):
    with pytest.raises(
        CheckpointNotCachedError,
        match=(
            r"policy.path='someone/not-downloaded' \(revision main\) is not in the local Hugging Face cache.*"
            r"Download it first with `hf download someone/not-downloaded` while online, or give a local checkpoint folder"
        ),
    ):
        policy_class.from_pretrained("someone/not-downloaded")


def test_lerobot_eval_repo_id_missing_offline_says_how_to_fix_it(tmp_path):
    result = run(
        [
            "lerobot-eval",
            "--policy.path=someone/not-downloaded",
            "--env.type=metaworld_fast",
            "--env.task=box-close-v3",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        cwd=tmp_path,
        HF_HUB_CACHE=str(tmp_path / "empty_cache"),
    )
    assert result.returncode != 0
    assert (
        "CheckpointNotCachedError: policy.path='someone/not-downloaded' (revision main) is not in the local "
        "Hugging Face cache"
    ) in result.stderr
    assert (
        "`hf download someone/not-downloaded`" in result.stderr
        and "give a local checkpoint folder" in result.stderr
    )


# --- seeding ----------------------------------------------------------------------------------------


def first_losses(data, config, dataset_name, seed, steps=4):
    set_seed(seed)  # what lerobot-train does with --seed
    dataset = load_for_policy(data / dataset_name, config)
    policy, preprocessor, _ = build(config, dataset)
    return train_steps(policy, preprocessor, dataset, steps=steps, seed=seed)[1]


@pytest.mark.parametrize("policy_type", ["codig_motion", "codig_guidance"])
def test_same_seed_gives_the_same_first_losses(data, checkpoints, policy_type):
    def config():
        return (
            CoDiGMotionConfig(**SMALL)
            if policy_type == "codig_motion"
            else guidance_config(checkpoints["codig_motion"])
        )

    dataset_name = "motion" if policy_type == "codig_motion" else "visual"
    first = first_losses(data, config(), dataset_name, seed=3)
    assert first == first_losses(data, config(), dataset_name, seed=3)
    assert first != first_losses(data, config(), dataset_name, seed=4)
