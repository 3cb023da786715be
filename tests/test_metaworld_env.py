"""The ``metaworld_fast`` env type: LeRobot's MetaWorld semantics with a configurable image size/quality.

CPU-only, offline, fixed seeds. The stock env (LeRobot's ``lerobot.envs.metaworld.MetaworldEnv``) is the
reference for every semantic check.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from lerobot.configs import FeatureType  # noqa: E402
from lerobot.envs.configs import EnvConfig  # noqa: E402
from lerobot.envs.configs import MetaworldEnv as StockMetaworldConfig  # noqa: E402
from lerobot.envs.factory import make_env, make_env_config  # noqa: E402
from lerobot.envs.metaworld import TASK_DESCRIPTIONS  # noqa: E402
from lerobot.envs.metaworld import MetaworldEnv as StockMetaworldEnv  # noqa: E402
from lerobot.envs.utils import env_to_policy_features, preprocess_observation  # noqa: E402

import lerobot_codig  # noqa: E402, F401  (registers the env type)
from lerobot_codig.envs.metaworld_fast import (  # noqa: E402
    MetaworldFastConfig,
    MetaworldFastEnv,
    expert_policy_for,
)

TASK = "box-close-v3"
VENV_BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def stock_env():
    env = StockMetaworldEnv(TASK, obs_type="pixels_agent_pos")
    yield env
    env.close()


@pytest.fixture(scope="module")
def fast_env():
    env = MetaworldFastEnv(TASK)
    yield env
    env.close()


def _make_current(env) -> None:
    """LeRobot's stock env renders into whichever GL context is current (the newest env's)."""
    if env._env is None:
        return
    viewer = env._env.mujoco_renderer._viewers.get("rgb_array")
    if viewer is not None:
        viewer.make_context_current()


def _expert_action(env, expert) -> np.ndarray:
    return np.clip(expert.get_action(env.last_raw_obs), -1, 1).astype(np.float32)


# ---- config / registration ---------------------------------------------------------------------


def test_env_type_is_registered_with_lerobot():
    assert EnvConfig.get_choice_class("metaworld_fast") is MetaworldFastConfig
    cfg = make_env_config("metaworld_fast", task=TASK)
    assert isinstance(cfg, MetaworldFastConfig)
    assert cfg.type == "metaworld_fast"
    stock = StockMetaworldConfig(task=TASK)
    assert cfg.fps == stock.fps == 80
    assert cfg.features_map == stock.features_map
    assert cfg.image_size == 96 and cfg.render_quality == "fast" and cfg.episode_length == 500


def test_cli_style_parsing_through_draccus():
    import draccus

    @dataclass
    class Wrapper:
        env: EnvConfig | None = None

    w = draccus.parse(
        Wrapper,
        args=[
            "--env.type=metaworld_fast",
            f"--env.task={TASK}",
            "--env.image_size=64",
            "--env.episode_length=20",
        ],
    )
    assert isinstance(w.env, MetaworldFastConfig)
    assert (w.env.image_size, w.env.episode_length) == (64, 20)
    assert w.env.features["pixels/top"].shape == (64, 64, 3)


@pytest.mark.parametrize("image_size", [64, 96, 128])
def test_features_follow_image_size(image_size):
    cfg = MetaworldFastConfig(task=TASK, image_size=image_size)
    pf = env_to_policy_features(cfg)
    assert set(pf) == {"action", "observation.state", "observation.image"}
    assert pf["observation.image"].shape == (3, image_size, image_size)
    assert pf["observation.image"].type is FeatureType.VISUAL
    assert pf["observation.state"].shape == (4,)
    assert pf["action"].shape == (4,)
    assert cfg.gym_kwargs["image_size"] == image_size


def test_features_for_other_obs_types():
    pixels = env_to_policy_features(MetaworldFastConfig(task=TASK, obs_type="pixels", image_size=32))
    assert set(pixels) == {"action", "observation.image"}
    assert pixels["observation.image"].shape == (3, 32, 32)
    state = env_to_policy_features(MetaworldFastConfig(task=TASK, obs_type="agent_pos"))
    assert set(state) == {"action", "observation.state"}


@pytest.mark.parametrize(
    ("kwargs", "needles"),
    [
        ({"task": "box-clse-v3"}, ["task='box-clse-v3'", "box-close-v3", "Fix"]),
        ({"image_size": 0}, ["image_size=0", "positive", "Fix"]),
        ({"image_size": -5}, ["image_size=-5", "Fix"]),
        ({"render_quality": "ultra"}, ["render_quality='ultra'", "fast", "default"]),
        ({"episode_length": 0}, ["episode_length=0", "Fix"]),
        ({"obs_type": "state"}, ["obs_type='state'", "agent_pos"]),
    ],
)
def test_config_rejects_bad_values_with_named_field(kwargs, needles):
    with pytest.raises(ValueError) as err:
        MetaworldFastConfig(**{"task": TASK, **kwargs})
    for needle in needles:
        assert needle in str(err.value)


def test_env_rejects_unknown_task_with_close_matches():
    with pytest.raises(ValueError, match="Close matches: .*door-open-v3"):
        MetaworldFastEnv("door-opn-v3")


def test_task_prefix_and_difficulty_groups_like_lerobot():
    assert MetaworldFastConfig(task="metaworld-box-close-v3").task == "metaworld-box-close-v3"
    MetaworldFastConfig(task="easy")  # a LeRobot difficulty group is accepted
    MetaworldFastConfig(task="box-close-v3,door-open-v3")


# ---- semantics vs LeRobot's stock env ----------------------------------------------------------


@pytest.mark.filterwarnings("ignore:Constant")
def test_same_spaces_description_and_poses_as_stock(stock_env, fast_env):
    assert fast_env.action_space == stock_env.action_space
    assert fast_env.observation_space["agent_pos"] == stock_env.observation_space["agent_pos"]
    assert fast_env.observation_space["pixels"].shape == (96, 96, 3)
    assert fast_env.task_description == stock_env.task_description == TASK_DESCRIPTIONS[TASK]
    assert fast_env.camera_name == stock_env.camera_name == "corner2"

    s_obs, s_info = stock_env.reset(seed=7)
    f_obs, f_info = fast_env.reset(seed=7)
    assert s_info == f_info == {"is_success": False}
    np.testing.assert_array_equal(f_obs["agent_pos"], s_obs["agent_pos"])
    np.testing.assert_array_equal(f_obs["agent_pos"], fast_env.last_raw_obs[:4])
    # same seed -> same object poses and the same full simulator state
    np.testing.assert_array_equal(fast_env._env._last_rand_vec, stock_env._env._last_rand_vec)
    np.testing.assert_array_equal(fast_env._env.data.qpos, stock_env._env.data.qpos)
    obj_pose_7 = fast_env.last_raw_obs[4:11].copy()

    expert = expert_policy_for(TASK)
    for _ in range(6):
        action = _expert_action(fast_env, expert)
        s = stock_env.step(action)
        f = fast_env.step(action)
        np.testing.assert_array_equal(f[0]["agent_pos"], s[0]["agent_pos"])
        assert f[1] == s[1]  # reward
        assert f[2:4] == s[2:4]  # terminated, truncated
        assert f[4]["is_success"] == s[4]["is_success"]
        assert f[0]["pixels"].shape == (96, 96, 3) and f[0]["pixels"].dtype == np.uint8
    np.testing.assert_array_equal(fast_env._env.data.qpos, stock_env._env.data.qpos)

    # another seed moves the objects; the first seed gives them back, even on a used env
    fast_env.reset(seed=8)
    assert not np.allclose(fast_env.last_raw_obs[4:11], obj_pose_7)
    fast_env.reset(seed=7)
    np.testing.assert_array_equal(fast_env.last_raw_obs[4:11], obj_pose_7)


def test_default_quality_at_480_is_pixel_identical_to_stock(stock_env):
    env = MetaworldFastEnv(TASK, image_size=480, render_quality="default")
    try:
        f_obs, _ = env.reset(seed=3)
        _make_current(stock_env)
        s_obs, _ = stock_env.reset(seed=3)
        assert s_obs["pixels"].std() > 10
        assert f_obs["pixels"].shape == s_obs["pixels"].shape == (480, 480, 3)
        np.testing.assert_array_equal(f_obs["pixels"], s_obs["pixels"])
    finally:
        env.close()


def test_image_is_flipped_corner2_view_at_image_size():
    env = MetaworldFastEnv(TASK, image_size=64)
    try:
        obs, _ = env.reset(seed=3)
        assert obs["pixels"].shape == (64, 64, 3) and obs["pixels"].dtype == np.uint8
        assert env.observation_space["pixels"].shape == (64, 64, 3)
        raw = env._env.render()  # the simulator's own (unflipped) frame of the same state
        np.testing.assert_array_equal(obs["pixels"], np.flip(raw, (0, 1)))
        np.testing.assert_array_equal(env.render(), obs["pixels"])  # render() gives the same frame
        assert obs["pixels"].std() > 10  # a real picture, not a blank buffer
        # fast quality really is a different (cheaper) rendering of the same scene
        default_env = MetaworldFastEnv(TASK, image_size=64, render_quality="default")
        try:
            d_obs, _ = default_env.reset(seed=3)
            assert not np.array_equal(d_obs["pixels"], obs["pixels"])
            assert np.abs(d_obs["pixels"].astype(float) - obs["pixels"].astype(float)).mean() < 40
        finally:
            default_env.close()
    finally:
        env.close()


def test_several_envs_in_one_process_each_render_their_own_frame():
    """gymnasium renders into the current GL context, i.e. the newest env's; ours switches to its own."""
    a = MetaworldFastEnv(TASK, image_size=64)
    b = MetaworldFastEnv(TASK, image_size=48, render_quality="default")
    try:
        first, _ = a.reset(seed=5)
        b_obs, _ = b.reset(seed=6)  # b's context is now the current one
        again, _ = a.reset(seed=5)
        np.testing.assert_array_equal(again["pixels"], first["pixels"])
        b_again, _ = b.reset(seed=6)
        np.testing.assert_array_equal(b_again["pixels"], b_obs["pixels"])
    finally:
        a.close()
        b.close()


def test_agent_pos_obs_type_never_renders():
    env = MetaworldFastEnv(TASK, obs_type="agent_pos")
    try:
        obs, _ = env.reset(seed=0)
        assert set(obs) == {"agent_pos"} and set(env.observation_space.spaces) == {"agent_pos"}
        for _ in range(5):
            obs, *_ = env.step(np.zeros(4, dtype=np.float32))
        assert obs["agent_pos"].shape == (4,)
        assert env._env.mujoco_renderer._viewers == {}  # no GL context was ever created
    finally:
        env.close()


def test_episode_length_sets_max_steps_and_truncates():
    env = MetaworldFastEnv(TASK, obs_type="agent_pos", episode_length=5)
    try:
        assert env._max_episode_steps == 5
        env.reset(seed=0)
        truncs = [env.step(np.zeros(4, dtype=np.float32))[3] for _ in range(5)]
        assert truncs == [False, False, False, False, True]
        env.reset(seed=0)  # the counter restarts with each episode
        assert env.step(np.zeros(4, dtype=np.float32))[3] is False
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Constant")
def test_success_signal_matches_stock(stock_env, monkeypatch):
    """The expert solves box-close; both wrappers report success on the same step, the same way."""
    env = MetaworldFastEnv(TASK, obs_type="agent_pos")
    expert = expert_policy_for(TASK)
    try:
        env.reset(seed=1)
        actions, rewards, successes, terminated = [], [], [], False
        for _ in range(500):
            action = _expert_action(env, expert)
            _, reward, terminated, truncated, info = env.step(action)
            actions.append(action)
            rewards.append(reward)
            successes.append(info["is_success"])
            if terminated or truncated:
                break
        assert terminated and successes[-1] and not any(successes[:-1])
        assert info["final_info"] == {"task": TASK, "done": False, "is_success": True}
        assert 50 < len(actions) < 500
    finally:
        env.close()

    # Replay in LeRobot's env. Rendering does not touch physics, so stub its 480x480 render for speed.
    monkeypatch.setattr(stock_env._env, "render", lambda: np.zeros((480, 480, 3), dtype=np.uint8))
    stock_env.reset(seed=1)
    for i, action in enumerate(actions):
        _, reward, s_term, _, s_info = stock_env.step(action)
        assert reward == rewards[i]
        assert s_info["is_success"] == successes[i]
        assert s_term == (i == len(actions) - 1)
    assert s_info["final_info"] == info["final_info"]


def test_lerobot_make_env_builds_vectorised_fast_envs():
    cfg = MetaworldFastConfig(task=TASK, image_size=48, episode_length=30)
    envs = make_env(cfg, n_envs=2)
    vec = envs[TASK][0]
    try:
        obs, _ = vec.reset(seed=[1000, 1001])
        assert obs["pixels"].shape == (2, 48, 48, 3)
        assert tuple(vec.call("_max_episode_steps")) == (30, 30)
        assert list(vec.call("task_description")) == [TASK_DESCRIPTIONS[TASK]] * 2
        batch = preprocess_observation(obs)
        assert batch["observation.image"].shape == (2, 3, 48, 48)
        assert batch["observation.state"].shape == (2, 4)
        assert not np.allclose(vec.envs[0].last_raw_obs[4:7], vec.envs[1].last_raw_obs[4:7])
        obs, *_ = vec.step(np.zeros((2, 4), dtype=np.float32))
        assert min(obs["pixels"][0].std(), obs["pixels"][1].std()) > 10
    finally:
        vec.close()


# ---- the real lerobot-eval console script ------------------------------------------------------


def _save_tiny_diffusion_policy(path: Path, image_size: int) -> None:
    import torch
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    feats = env_to_policy_features(MetaworldFastConfig(task=TASK, image_size=image_size))
    cfg = DiffusionConfig(
        input_features={k: v for k, v in feats.items() if v.type is not FeatureType.ACTION},
        output_features={k: v for k, v in feats.items() if v.type is FeatureType.ACTION},
        down_dims=(32, 64),
        horizon=8,
        n_action_steps=4,
        pretrained_backbone_weights=None,
        use_group_norm=True,
        crop_shape=None,
        num_inference_steps=4,
        device="cpu",
        push_to_hub=False,
    )

    def box(shape, lo, hi):
        return {
            "min": torch.full(shape, lo),
            "max": torch.full(shape, hi),
            "mean": torch.full(shape, (lo + hi) / 2),
            "std": torch.ones(shape),
        }

    stats = {
        "observation.state": box((4,), -1.0, 1.0),
        "action": box((4,), -1.0, 1.0),
        "observation.image": box((3, 1, 1), 0.0, 1.0),
    }
    torch.manual_seed(0)
    policy = DiffusionPolicy(cfg)
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    policy.save_pretrained(path)
    pre.save_pretrained(path)
    post.save_pretrained(path)


@pytest.mark.slow
def test_lerobot_eval_cli_runs_metaworld_fast(tmp_path):
    policy_dir = tmp_path / "policy"
    out_dir = tmp_path / "eval"
    _save_tiny_diffusion_policy(policy_dir, image_size=64)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "HF_LEROBOT_HOME": str(tmp_path / "hf")}
    cmd = [
        str(VENV_BIN / "lerobot-eval"),
        f"--policy.path={policy_dir}",
        "--env.type=metaworld_fast",
        f"--env.task={TASK}",
        "--env.image_size=64",
        "--env.episode_length=20",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--policy.device=cpu",
        f"--output_dir={out_dir}",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    info = json.loads((out_dir / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
    assert info["per_group"][TASK]["n_episodes"] == 1
    assert len(info["per_task"][0]["metrics"]["successes"]) == 1
    # the episode video is rendered at the env's image size and no longer than episode_length
    import av

    (video,) = info["overall"]["video_paths"]
    with av.open(video) as container:
        stream = container.streams.video[0]
        assert (stream.width, stream.height) == (64, 64)
        n_frames = sum(1 for _ in container.decode(video=0))
    assert 1 <= n_frames <= 21
