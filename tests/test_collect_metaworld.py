"""``codig-collect-metaworld``: scripted-expert MetaWorld demos written as LeRobotDatasets.

CPU-only, offline, fixed seeds. Bad-input tests never start the simulator.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import SimpleNamespace

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from lerobot.envs.metaworld import TASK_DESCRIPTIONS  # noqa: E402

import lerobot_codig  # noqa: E402, F401
from lerobot_codig.data import collect_metaworld as cm  # noqa: E402
from lerobot_codig.data.collect_metaworld import (  # noqa: E402
    EVAL_SEED_END,
    EVAL_SEED_START,
    MOTION_DEMO_SEED_START,
    VISUAL_DEMO_SEED_END,
    VISUAL_DEMO_SEED_START,
    assert_disjoint_seeds,
    collect_metaworld,
    lerobot_eval_seeds,
    main,
)
from lerobot_codig.envs.metaworld_fast import MetaworldFastEnv, expert_policy_for  # noqa: E402

TASK = "box-close-v3"
DESCRIPTION = TASK_DESCRIPTIONS[TASK]


def _no_leftovers(parent: Path) -> None:
    hidden = [p.name for p in parent.iterdir() if p.name.startswith(".")]
    assert hidden == [], f"temporary folders left behind: {hidden}"


# ---- seed convention ---------------------------------------------------------------------------


def test_seed_ranges_are_disjoint_by_construction():
    assert VISUAL_DEMO_SEED_START == 0 and MOTION_DEMO_SEED_START == 100_000
    assert VISUAL_DEMO_SEED_END <= EVAL_SEED_START < EVAL_SEED_END <= MOTION_DEMO_SEED_START
    assert lerobot_eval_seeds(1000, 50, 1) == list(range(1000, 1050))
    assert lerobot_eval_seeds(1000, 5, 2) == list(range(1000, 1006))  # whole batches
    eval_seeds = lerobot_eval_seeds(EVAL_SEED_START, 500, 10)
    assert_disjoint_seeds(range(VISUAL_DEMO_SEED_START, VISUAL_DEMO_SEED_END), eval_seeds)
    assert_disjoint_seeds(range(MOTION_DEMO_SEED_START, MOTION_DEMO_SEED_START + 10_000), eval_seeds)
    with pytest.raises(ValueError, match=r"1 demonstration seed\(s\) are also evaluation seeds: 1003"):
        assert_disjoint_seeds([1, 2, 1003], lerobot_eval_seeds(1000, 10))


def test_lerobot_eval_seeds_matches_lerobot_eval_policy(monkeypatch):
    """Run LeRobot's own eval_policy loop (rollouts stubbed) and read back the seeds it used."""
    import lerobot.scripts.lerobot_eval as le
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    seen: list[list[int]] = []

    def fake_rollout(env, policy, *args, seeds=None, **kwargs):
        seen.append(list(seeds))
        b = env.num_envs
        return {
            "action": torch.zeros(b, 1, 4),
            "reward": torch.zeros(b, 1),
            "success": torch.zeros(b, 1, dtype=torch.bool),
            "done": torch.ones(b, 1, dtype=torch.bool),
        }

    monkeypatch.setattr(le, "rollout", fake_rollout)
    policy = DiffusionPolicy.__new__(DiffusionPolicy)  # only the isinstance check and .eval() are used
    torch.nn.Module.__init__(policy)
    identity = lambda x: x  # noqa: E731
    info = le.eval_policy(
        env=SimpleNamespace(num_envs=2),
        policy=policy,
        env_preprocessor=identity,
        env_postprocessor=identity,
        preprocessor=identity,
        postprocessor=identity,
        n_episodes=5,
        start_seed=1000,
    )
    used = [s for batch in seen for s in batch]
    assert used == lerobot_eval_seeds(1000, 5, 2)
    assert [ep["seed"] for ep in info["per_episode"]] == lerobot_eval_seeds(1000, 5, 2)[:5]


# ---- bad inputs fail early, naming the field, the value and the fix ------------------------------


@pytest.mark.parametrize(
    ("kwargs", "needles"),
    [
        ({"task": "box-clos-v3"}, ["task='box-clos-v3'", "Close matches: box-close-v3", "Fix"]),
        ({"task": "not-a-task"}, ["task='not-a-task'", "Fix"]),
        ({"episodes": 0}, ["episodes=0", "positive", "--episodes"]),
        ({"episodes": -3}, ["episodes=-3", "--episodes"]),
        ({"image_size": 0}, ["image_size=0", "--image-size"]),
        ({"image_size": -1}, ["image_size=-1", "--image-size"]),
        ({"max_steps": 0}, ["max_steps=0", "--max-steps"]),
        ({"render_quality": "ultra"}, ["render_quality='ultra'", "fast", "default"]),
        ({"mode": "pixels"}, ["mode='pixels'", "visual", "motion"]),
        ({"env_backend": "gpu"}, ["env_backend='gpu'", "stock"]),
        ({"env_backend": "stock", "image_size": 96}, ["image_size=96", "480", "--env-backend fast"]),
        ({"env_backend": "stock", "render_quality": "fast"}, ["render_quality='fast'", "stock"]),
        ({"seed_start": 1000}, ["seed_start=1000", "evaluation seeds", "Fix"]),
        ({"seed_start": 0, "episodes": 1001}, ["seed_start=0", "0..1000", "Fix"]),
        ({"seed_start": -1}, ["seed_start=-1", "Fix"]),
        ({"episodes": 2, "max_attempts": 1}, ["max_attempts=1", "Fix"]),
        ({"repo_id": ""}, ["repo_id=''", "--repo-id"]),
    ],
)
def test_bad_inputs_are_refused_before_any_work(tmp_path, kwargs, needles):
    root = tmp_path / "ds"
    args = {"root": root, "repo_id": "local/ds", "task": TASK, "episodes": 1, "progress": False, **kwargs}
    with pytest.raises(ValueError) as err:
        collect_metaworld(**args)
    for needle in needles:
        assert needle in str(err.value), str(err.value)
    assert not root.exists()
    _no_leftovers(tmp_path)


def test_existing_root_is_refused_with_the_fix(tmp_path, capsys):
    root = tmp_path / "ds"
    root.mkdir()
    (root / "keep.txt").write_text("old data")
    with pytest.raises(FileExistsError) as err:
        collect_metaworld(root=root, repo_id="local/ds", episodes=1, mode="motion", progress=False)
    assert str(root) in str(err.value) and "--overwrite" in str(err.value)
    assert (root / "keep.txt").read_text() == "old data"

    with pytest.raises(SystemExit) as exit_info:
        main(["--root", str(root), "--repo-id", "local/ds", "--mode", "motion", "--episodes", "1", "--quiet"])
    assert exit_info.value.code == 2
    stderr = capsys.readouterr().err
    assert str(root) in stderr and "--overwrite" in stderr


def test_cli_reports_bad_values(tmp_path, capsys):
    base = ["--root", str(tmp_path / "ds"), "--repo-id", "local/ds", "--quiet"]
    for extra, needle in [
        (["--episodes", "0"], "episodes=0"),
        (["--image-size", "0"], "image_size=0"),
        (["--task", "box-close"], "Close matches: box-close-v3"),
        (["--mode", "both", "--motion-episodes", "0"], "motion_episodes=0"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            main(base + extra)
        assert exit_info.value.code == 2
        assert needle in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()


# ---- collection --------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Constant")
def test_visual_and_motion_datasets_via_cli(tmp_path, capsys):
    vis_root, mot_root = tmp_path / "vis", tmp_path / "mot"
    rc = main([
        "--mode", "both", "--task", TASK,
        "--root", str(vis_root), "--repo-id", "local/vis", "--episodes", "2",
        "--motion-root", str(mot_root), "--motion-repo-id", "local/mot", "--motion-episodes", "3",
        "--max-steps", "40", "--quiet",
    ])  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "visual/motion cost:" in out and "per step" in out
    _no_leftovers(tmp_path)

    vis_sum = json.loads((vis_root / cm.SUMMARY_FILENAME).read_text())
    mot_sum = json.loads((mot_root / cm.SUMMARY_FILENAME).read_text())
    assert vis_sum["seeds"] == [0, 1] and mot_sum["seeds"] == [100000, 100001, 100002]
    assert vis_sum["episode_lengths"] == [40, 40] and mot_sum["episode_lengths"] == [40, 40, 40]
    # motion data is cheaper: no rendering, no video
    assert mot_sum["env_step_ms"] < vis_sum["env_step_ms"]
    assert mot_sum["wall_ms_per_step"] < vis_sum["wall_ms_per_step"]

    vis = LeRobotDataset("local/vis", root=vis_root)
    assert vis.fps == 80
    assert vis.num_episodes == 2 and vis.num_frames == 80 == vis_sum["frames"]
    assert vis.meta.camera_keys == ["observation.image"] == vis.meta.video_keys
    assert vis.features["observation.image"]["shape"] == (96, 96, 3)
    assert vis.features["observation.state"]["shape"] == (4,)
    assert vis.features["action"]["shape"] == (4,)
    assert (vis_root / "videos").is_dir()
    frame = vis[0]
    assert frame["observation.image"].shape == (3, 96, 96)
    assert frame["task"] == DESCRIPTION

    mot = LeRobotDataset("local/mot", root=mot_root)
    assert mot.num_episodes == 3 and mot.num_frames == 120 == mot_sum["frames"]
    assert set(mot.features) >= {"observation.state", "action"}
    assert not any(k.startswith("observation.image") for k in mot.features)
    assert mot.meta.camera_keys == [] and not (mot_root / "videos").exists()
    assert [int(n) for n in mot.meta.episodes["length"]] == [40, 40, 40]

    # the data is what the env and the expert give for that seed: replay episode 1 (seed 100001)
    env = MetaworldFastEnv(TASK, obs_type="agent_pos")
    expert = expert_policy_for(TASK)
    try:
        obs, _ = env.reset(seed=100001)
        start = 40
        for t in range(40):
            row = mot[start + t]
            assert row["episode_index"].item() == 1 and row["task"] == DESCRIPTION
            action = np.clip(expert.get_action(env.last_raw_obs), -1, 1).astype(np.float32)
            np.testing.assert_allclose(row["observation.state"].numpy(), obs["agent_pos"], rtol=0, atol=1e-6)
            np.testing.assert_allclose(row["action"].numpy(), action, rtol=0, atol=1e-6)
            obs, *_ = env.step(action)
    finally:
        env.close()

    # and the visual frames are the env's camera images for that seed (up to video compression)
    env = MetaworldFastEnv(TASK, image_size=96)
    try:
        obs, _ = env.reset(seed=0)
        decoded = (vis[0]["observation.image"].permute(1, 2, 0).numpy() * 255).astype(np.float32)
        assert np.abs(decoded - obs["pixels"].astype(np.float32)).mean() < 8
        np.testing.assert_allclose(vis[0]["observation.state"].numpy(), obs["agent_pos"], atol=1e-6)
    finally:
        env.close()


@pytest.mark.slow
def test_only_successful_retries_past_failures_and_expert_succeeds(tmp_path):
    """Seed 100003 is a box-close episode the expert fails within 500 steps; the others succeed."""
    root = tmp_path / "mot"
    s = collect_metaworld(
        root=root, repo_id="local/mot", task=TASK, episodes=4, mode="motion", only_successful=True,
        progress=False,
    )  # fmt: skip
    assert s["episodes"] == 4 and s["successes"] == 4
    assert s["failed"] == 1 and s["failed_seeds"] == [100003] and s["attempts"] == 5
    assert s["seeds"] == [100000, 100001, 100002, 100004]
    assert all(50 < n < 500 for n in s["episode_lengths"])  # full episodes that end on success
    ds = LeRobotDataset("local/mot", root=root)
    assert ds.num_episodes == 4 and ds.num_frames == sum(s["episode_lengths"])
    assert s["wall_s_per_episode"] > 0 and s["env_step_ms"] > 0


@pytest.mark.slow
def test_all_failures_write_nothing(tmp_path):
    root = tmp_path / "mot"
    with pytest.raises(RuntimeError, match="No episode was collected"):
        collect_metaworld(
            root=root, repo_id="local/mot", episodes=1, mode="motion", only_successful=True,
            max_steps=10, max_attempts=2, progress=False,
        )  # fmt: skip
    assert not root.exists()
    _no_leftovers(tmp_path)


@pytest.mark.slow
def test_interrupted_collection_leaves_no_dataset(tmp_path, monkeypatch):
    calls = {"n": 0}
    original = MetaworldFastEnv.step

    def flaky_step(self, action):
        calls["n"] += 1
        if calls["n"] > 15:
            raise RuntimeError("simulated crash")
        return original(self, action)

    monkeypatch.setattr(MetaworldFastEnv, "step", flaky_step)
    root = tmp_path / "mot"
    with pytest.raises(RuntimeError, match="simulated crash"):
        collect_metaworld(
            root=root, repo_id="local/mot", episodes=3, mode="motion", max_steps=10, progress=False
        )
    assert not root.exists()
    _no_leftovers(tmp_path)


@pytest.mark.slow
def test_overwrite_replaces_existing_root(tmp_path):
    root = tmp_path / "vis"
    root.mkdir()
    (root / "stale.txt").write_text("old")
    s = collect_metaworld(
        root=root, repo_id="local/vis", episodes=1, mode="visual", image_size=32, use_videos=False,
        max_steps=5, overwrite=True, progress=False,
    )  # fmt: skip
    assert not (root / "stale.txt").exists()
    _no_leftovers(tmp_path)
    ds = LeRobotDataset("local/vis", root=root)
    assert ds.num_frames == 5 == s["frames"]
    assert ds.features["observation.image"]["dtype"] == "image"
    assert ds.features["observation.image"]["shape"] == (32, 32, 3)
    assert ds[0]["observation.image"].shape == (3, 32, 32)
    assert not (root / "videos").exists()


@pytest.mark.slow
def test_stock_backend_records_lerobot_480_images_and_same_data(tmp_path):
    stock = collect_metaworld(
        root=tmp_path / "stock", repo_id="local/stock", episodes=1, mode="visual", env_backend="stock",
        max_steps=3, use_videos=False, progress=False,
    )  # fmt: skip
    fast = collect_metaworld(
        root=tmp_path / "fast", repo_id="local/fast", episodes=1, mode="visual", max_steps=3,
        use_videos=False, progress=False,
    )  # fmt: skip
    assert (stock["image_size"], stock["render_quality"]) == (480, "default")
    assert fast["image_size"] == 96
    a = LeRobotDataset("local/stock", root=tmp_path / "stock")
    b = LeRobotDataset("local/fast", root=tmp_path / "fast")
    assert a.features["observation.image"]["shape"] == (480, 480, 3)
    assert b.features["observation.image"]["shape"] == (96, 96, 3)
    for i in range(3):
        np.testing.assert_array_equal(a[i]["observation.state"].numpy(), b[i]["observation.state"].numpy())
        np.testing.assert_array_equal(a[i]["action"].numpy(), b[i]["action"].numpy())
        assert a[i]["task"] == b[i]["task"] == DESCRIPTION
