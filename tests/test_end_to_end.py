"""The user's workflow exactly as written in the README, through the real console scripts:
collect demos from a real simulator, ``lerobot-train`` a motion prior, ``lerobot-train`` CoDiG
against it (prior given by Hub repo id, resolved offline from a cache the test writes), delete
the prior, then ``lerobot-eval`` the CoDiG policy by repo id on MetaWorld. No plugin flag anywhere."""

from __future__ import annotations

import json
import shutil

import pytest
from safetensors.torch import load_file

from lerobot_codig.data.collect_metaworld import collect_metaworld
from tests.lerobot_helpers import run_cli, write_hub_cache

SMALL_POLICY = [
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--policy.horizon=8",
    "--policy.n_action_steps=4",
    "--policy.dit_hidden_dim=32",
    "--policy.dit_depth=1",
    "--policy.dit_num_heads=2",
    "--policy.vision_channels=[8,16]",
    "--policy.image_feature_dim=16",
    "--policy.image_size=[32,32]",
    "--policy.scheduler_warmup_steps=1",
]


def train_args(dataset, output, steps=4):
    return [
        "lerobot-train",
        f"--dataset.repo_id=local/{dataset.name}",
        f"--dataset.root={dataset}",
        f"--output_dir={output}",
        f"--steps={steps}",
        "--batch_size=4",
        f"--save_freq={steps}",
        "--log_freq=1",
        "--num_workers=0",
        "--wandb.enable=false",
        *SMALL_POLICY,
    ]


@pytest.mark.slow
def test_two_lerobot_train_runs_then_lerobot_eval(tmp_path):
    visual, motion = tmp_path / "visual", tmp_path / "motion"
    collect_metaworld(
        visual, "local/visual", episodes=2, mode="visual", image_size=32, max_steps=40, progress=False
    )
    collect_metaworld(motion, "local/motion", episodes=3, mode="motion", max_steps=40, progress=False)
    cache = tmp_path / "hub"
    hub_env = {"HF_HUB_CACHE": str(cache), "HF_HUB_OFFLINE": "1"}

    run_cli([*train_args(motion, tmp_path / "train_motion"), "--policy.type=codig_motion"], cwd=tmp_path)
    prior_folder = tmp_path / "train_motion" / "checkpoints" / "last" / "pretrained_model"
    write_hub_cache(cache, "lab/box-close-prior", prior_folder, commit="c" * 40)

    result = run_cli(
        [
            *train_args(visual, tmp_path / "train_codig"),
            "--policy.type=codig_guidance",
            "--policy.motion_prior_path=lab/box-close-prior",
        ],
        cwd=tmp_path,
        extra_env=hub_env,
    )
    assert "loss:" in result.stdout + result.stderr
    codig_folder = tmp_path / "train_codig" / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((codig_folder / "config.json").read_text())
    assert config["type"] == "codig_guidance"
    assert config["motion_prior_path"] == "lab/box-close-prior" and config["motion_prior_commit"] == "c" * 40
    prior_weights, codig_weights = (
        load_file(prior_folder / "model.safetensors"),
        load_file(codig_folder / "model.safetensors"),
    )
    for key, value in prior_weights.items():  # the frozen prior went through training untouched
        if key.startswith("model."):  # not the policy's own training_step counter
            assert (codig_weights["model.prior." + key.removeprefix("model.")] == value).all(), key

    shutil.rmtree(tmp_path / "train_motion")
    shutil.rmtree(cache / "models--lab--box-close-prior")
    write_hub_cache(cache, "lab/box-close-codig", codig_folder, commit="d" * 40)
    run_cli(
        [
            "lerobot-eval",
            "--policy.path=lab/box-close-codig",
            "--env.type=metaworld_fast",
            "--env.task=box-close-v3",
            "--env.image_size=32",
            "--env.episode_length=12",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            "--policy.num_inference_steps=4",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        cwd=tmp_path,
        extra_env=hub_env,
    )
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
    assert 0.0 <= info["overall"]["pc_success"] <= 100.0
    assert list((tmp_path / "eval" / "videos").rglob("*.mp4"))
