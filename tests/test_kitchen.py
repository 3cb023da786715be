"""Tests for the franka_kitchen LeRobot env type and the Kitchen Minari fixture recorder (CPU, offline)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from lerobot_codig.envs import kitchen
from lerobot_codig.envs.kitchen import (
    KITCHEN_COMPLETE_TASKS,
    FrankaKitchenEnv,
    FrankaKitchenLeRobotEnv,
    completed_subtasks,
    count_completed_subtasks,
    mean_completed_subtasks,
    record_kitchen_minari,
)

STATE_DIM, ENV_STATE_DIM, ACTION_DIM = 9, 52, 9


def _set_task_done(env: FrankaKitchenLeRobotEnv, task: str) -> None:
    """Put the joints of ``task`` at their goal in the simulator."""
    import mujoco
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES

    k = env.kitchen
    k.data.qpos[OBS_ELEMENT_INDICES[task]] = OBS_ELEMENT_GOALS[task]
    mujoco.mj_forward(k.model, k.data)


class _PresetKitchenEnv(FrankaKitchenLeRobotEnv):
    """Kitchen env whose reset puts some tasks at their goal (they complete on the first step)."""

    def __init__(self, preset_done: tuple[str, ...], **kwargs):
        super().__init__(**kwargs)
        self.preset_done = preset_done

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        for task in self.preset_done:
            _set_task_done(self, task)
        return obs, info


def _tiny_diffusion(seed: int = 0):
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    torch.manual_seed(seed)
    cfg = DiffusionConfig(
        input_features={
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
            "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))},
        down_dims=(32, 64),
        horizon=8,
        n_action_steps=4,
        num_inference_steps=10,
        pretrained_backbone_weights=None,
        device="cpu",
        push_to_hub=False,
    )

    def stats(d):
        return {"mean": torch.zeros(d), "std": torch.ones(d), "min": -torch.ones(d), "max": torch.ones(d)}

    dataset_stats = {
        "observation.state": stats(STATE_DIM),
        "observation.environment_state": stats(ENV_STATE_DIM),
        "action": stats(ACTION_DIM),
    }
    return cfg, DiffusionPolicy(cfg, dataset_stats=dataset_stats), dataset_stats


# ---------------------------------------------------------------------------------------------------------
# Config and env
# ---------------------------------------------------------------------------------------------------------


def test_goal_dims_match_gymnasium_robotics():
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import OBS_ELEMENT_GOALS

    assert {t: len(g) for t, g in OBS_ELEMENT_GOALS.items()} == kitchen.KITCHEN_TASK_GOAL_DIMS


def test_env_type_registered_with_features():
    from lerobot.configs.types import FeatureType
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.utils import env_to_policy_features

    cls = EnvConfig.get_choice_class("franka_kitchen")
    assert cls is FrankaKitchenEnv
    cfg = cls()
    assert cfg.type == "franka_kitchen"
    assert cfg.tasks_to_complete == ["microwave", "kettle", "light switch", "slide cabinet"]
    feats = env_to_policy_features(cfg)
    assert (
        feats["observation.state"].shape == (STATE_DIM,)
        and feats["observation.state"].type is FeatureType.STATE
    )
    assert feats["observation.environment_state"].shape == (ENV_STATE_DIM,)
    assert feats["observation.environment_state"].type is FeatureType.ENV
    assert feats["action"].shape == (ACTION_DIM,)

    two = cls(tasks_to_complete=["microwave", "kettle"])
    assert two.features["environment_state"].shape == (41 + 1 + 7,)
    no_env = cls(env_state_spec="")
    assert "environment_state" not in no_env.features
    with pytest.raises(ValueError, match="unknown tasks_to_complete"):
        cls(tasks_to_complete=["microwave", "dishes"])


def test_reset_step_shapes_and_info():
    cfg = FrankaKitchenEnv(episode_length=3, render_mode=None)
    vec = cfg.create_envs(n_envs=2)["franka_kitchen"][0]
    try:
        assert vec.single_action_space.shape == (ACTION_DIM,)
        assert np.all(vec.single_action_space.low == -1) and np.all(vec.single_action_space.high == 1)
        obs, info = vec.reset(seed=[0, 1])
        assert obs["agent_pos"].shape == (2, STATE_DIM)
        assert obs["environment_state"].shape == (2, ENV_STATE_DIM)
        assert info["n_subtasks_completed"].tolist() == [0, 0]
        assert vec.call("_max_episode_steps") == (3, 3)
        assert "microwave" in vec.call("task_description")[0] and vec.call("task") == ("franka_kitchen",) * 2
        for _step in range(3):
            obs, reward, terminated, truncated, info = vec.step(np.zeros((2, ACTION_DIM), dtype=np.float32))
            assert reward.tolist() == [0.0, 0.0] and not terminated.any()
        assert truncated.all()  # episode_length reached
        assert info["final_info"]["is_success"].tolist() == [False, False]
        assert info["final_info"]["n_subtasks"].tolist() == [4, 4]
    finally:
        vec.close()


def test_observation_split_matches_raw_observation():
    env = FrankaKitchenLeRobotEnv(render_mode=None)
    try:
        obs, _ = env.reset(seed=3)
        raw = env.kitchen._get_obs(env.kitchen.robot_env._get_obs())
        mine = env.format_observation(raw)
        np.testing.assert_array_equal(mine["agent_pos"], raw["observation"][:9])
        goals = raw["desired_goal"]
        expected = np.concatenate([raw["observation"][18:]] + [goals[k] for k in sorted(goals)])
        np.testing.assert_array_equal(mine["environment_state"], expected)
        # The goal block is the D4RL 'complete' goals in sorted task order.
        np.testing.assert_allclose(
            obs["environment_state"][41:],
            [-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06, -0.69, -0.05, -0.75, 0.37],
        )
    finally:
        env.close()


def test_subtask_counting():
    env = FrankaKitchenLeRobotEnv(render_mode=None, episode_length=10)
    try:
        env.reset(seed=0)
        _set_task_done(env, "microwave")
        _, reward, terminated, _, info = env.step(np.zeros(ACTION_DIM))
        assert reward == 1.0 and not terminated
        assert info["n_subtasks_completed"] == 1 and info["subtasks_completed"] == "microwave"
        assert info["is_success"] is False and info["n_subtasks"] == 4
        _, reward, _, _, info = env.step(np.zeros(ACTION_DIM))  # a task counts once
        assert reward == 0.0 and info["n_subtasks_completed"] == 1
        assert count_completed_subtasks([info]) == 1

        for task in ("kettle", "light switch", "slide cabinet"):
            _set_task_done(env, task)
        _, reward, terminated, _, info = env.step(np.zeros(ACTION_DIM))
        assert reward == 3.0 and terminated and info["is_success"] is True
        assert info["n_subtasks_completed"] == 4
        assert sorted(info["subtasks_completed"].split(",")) == sorted(KITCHEN_COMPLETE_TASKS)

        from gymnasium_robotics.envs.franka_kitchen.kitchen_env import OBS_ELEMENT_GOALS

        achieved = {t: np.zeros_like(g) for t, g in OBS_ELEMENT_GOALS.items()}
        achieved["slide cabinet"] = np.array([0.30])  # 0.07 from the goal 0.37: within 0.3
        achieved["kettle"] = OBS_ELEMENT_GOALS["kettle"] + 0.2  # norm 0.53: not done
        assert completed_subtasks(achieved) == ["slide cabinet"]
    finally:
        env.close()


def test_lerobot_eval_policy_reports_subtasks_as_return():
    """Through LeRobot's own eval loop: an episode's sum_reward is its number of completed subtasks."""
    from gymnasium.vector import AutoresetMode
    from lerobot.envs.utils import freeze_after_episode_end
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.processor import PolicyProcessorPipeline
    from lerobot.scripts.lerobot_eval import eval_policy

    cfg, policy, stats = _tiny_diffusion()
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    kwargs = FrankaKitchenEnv(episode_length=6, render_mode=None).gym_kwargs
    fns = [
        freeze_after_episode_end(lambda: _PresetKitchenEnv(("microwave",), **kwargs)),
        freeze_after_episode_end(lambda: _PresetKitchenEnv(KITCHEN_COMPLETE_TASKS, **kwargs)),
        freeze_after_episode_end(lambda: _PresetKitchenEnv((), **kwargs)),
    ]
    vec = gym.vector.SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)
    try:
        identity = PolicyProcessorPipeline(steps=[])
        info = eval_policy(vec, policy, identity, identity, pre, post, n_episodes=3, start_seed=0)
    finally:
        vec.close()
    assert [ep["sum_reward"] for ep in info["per_episode"]] == [1.0, 4.0, 0.0]
    assert [ep["success"] for ep in info["per_episode"]] == [False, True, False]
    eval_info = {"per_task": [{"metrics": {"sum_rewards": [ep["sum_reward"] for ep in info["per_episode"]]}}]}
    assert mean_completed_subtasks(eval_info) == pytest.approx(5 / 3)


@pytest.mark.slow
def test_lerobot_eval_cli_franka_kitchen(tmp_path):
    from lerobot.policies.factory import make_pre_post_processors

    cfg, policy, stats = _tiny_diffusion()
    policy_dir = tmp_path / "policy"
    policy.save_pretrained(policy_dir)
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    pre.save_pretrained(policy_dir)
    post.save_pretrained(policy_dir)

    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}  # the env picks EGL when headless
    env.update(HF_HUB_OFFLINE="1", HF_LEROBOT_HOME=str(tmp_path / "hf_lerobot"))
    out = tmp_path / "eval"
    cmd = [
        str(Path(sys.executable).with_name("lerobot-eval")),
        f"--policy.path={policy_dir}",
        "--env.type=franka_kitchen",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--env.episode_length=10",
        "--policy.device=cpu",
        f"--output_dir={out}",
    ]
    res = subprocess.run(cmd, env=env, check=False, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-4000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
    assert info["overall"]["pc_success"] == 0.0  # an untrained policy cannot finish 4 tasks in 10 steps
    task = info["per_task"][0]
    assert task["task_group"] == "franka_kitchen"
    (n_done,) = task["metrics"]["sum_rewards"]
    assert n_done in (0.0, 1.0, 2.0, 3.0, 4.0)
    assert mean_completed_subtasks(out / "eval_info.json") == n_done == info["overall"]["avg_sum_reward"]
    (video,) = info["overall"]["video_paths"]
    assert Path(video).is_file() and Path(video).stat().st_size > 0


# ---------------------------------------------------------------------------------------------------------
# Minari recorder (test fixture)
# ---------------------------------------------------------------------------------------------------------


def test_record_kitchen_minari(tmp_path, monkeypatch):
    import minari

    path = record_kitchen_minari(tmp_path / "a", episodes=2, policy="random", seed=5, max_episode_steps=8)
    assert path == (tmp_path / "a" / "codig" / "kitchen" / "random-v0").absolute()
    ds = minari.MinariDataset(path / "data")
    assert ds.total_episodes == 2 and ds.total_steps == 16
    ep = ds[0]
    assert ep.observations["observation"].shape == (9, 59)  # T + 1 observations
    assert ep.actions.shape == (8, 9) and np.all(np.abs(ep.actions) <= 1)
    assert sorted(ep.observations["desired_goal"]) == sorted(KITCHEN_COMPLETE_TASKS)
    assert ep.truncations[-1] and ds.env_spec.id == "FrankaKitchen-v1"

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "a"))
    assert minari.load_dataset("codig/kitchen/random-v0").total_episodes == 2
    monkeypatch.delenv("MINARI_DATASETS_PATH")

    again = record_kitchen_minari(tmp_path / "b", episodes=2, policy="random", seed=5, max_episode_steps=8)
    np.testing.assert_array_equal(minari.MinariDataset(again / "data")[1].actions, ds[1].actions)
    zero = record_kitchen_minari(
        tmp_path / "c", episodes=1, policy="zero", max_episode_steps=4, dataset_id="codig/kitchen/zero-v0"
    )
    assert not minari.MinariDataset(zero / "data")[0].actions.any()
