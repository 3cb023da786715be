"""Tests for lerobot_codig.data.motion_only (CPU, offline, fixed seeds)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from lerobot_codig.data import motion_only as mo
from lerobot_codig.data.motion_only import MotionDatasetError

FPS = 10
EP_LENGTHS = (5, 7, 6)
CAM = "observation.images.cam"


# ---------------------------------------------------------------------------------------------------------
# Fixtures
# ---------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def video_source(tmp_path_factory) -> dict:
    """A LeRobotDataset with a video camera, an env state and a reward, written with LeRobotDataset.create."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path_factory.mktemp("src") / "video_ds"
    features = {
        "observation.state": {"dtype": "float32", "shape": (3,), "names": ["j0", "j1", "j2"]},
        "observation.environment_state": {"dtype": "float32", "shape": (4,), "names": None},
        "action": {"dtype": "float32", "shape": (2,), "names": ["a0", "a1"]},
        # 64x64: the default AV1 encoder (SVT-AV1) crashes on frames smaller than that.
        CAM: {"dtype": "video", "shape": (64, 64, 3), "names": ["height", "width", "channels"]},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("local/video_ds", fps=FPS, features=features, root=root, use_videos=True)
    rng = np.random.default_rng(0)
    episodes = []
    for ep, length in enumerate(EP_LENGTHS):
        state = rng.standard_normal((length, 3)).astype(np.float32)
        env_state = rng.standard_normal((length, 4)).astype(np.float32)
        action = rng.uniform(-1, 1, (length, 2)).astype(np.float32)
        for t in range(length):
            ds.add_frame(
                {
                    "observation.state": state[t],
                    "observation.environment_state": env_state[t],
                    "action": action[t],
                    CAM: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8),
                    "next.reward": np.array([0.5], dtype=np.float32),
                    "task": f"task {ep % 2}",
                }
            )
        ds.save_episode()
        episodes.append({"state": state, "env_state": env_state, "action": action})
    ds.finalize()
    assert (root / "videos").is_dir()
    return {"root": root, "episodes": episodes}


def _copy_source(video_source, tmp_path) -> Path:
    dst = tmp_path / "src_copy"
    shutil.copytree(video_source["root"], dst)
    return dst


@pytest.fixture
def no_video_decoding(monkeypatch):
    """Any attempt to decode a video frame fails the test."""
    from lerobot.datasets import dataset_reader, video_utils

    def boom(*args, **kwargs):
        raise AssertionError("a video was decoded during a motion-only conversion")

    monkeypatch.setattr(video_utils, "decode_video_frames", boom)
    monkeypatch.setattr(dataset_reader, "decode_video_frames", boom)
    for name in ("decode_video_frames_torchcodec", "decode_video_frames_torchvision"):
        if hasattr(video_utils, name):
            monkeypatch.setattr(video_utils, name, boom)


def _read_data(root: Path):
    import pandas as pd

    files = sorted((root / "data").glob("*/*.parquet"))
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


def _episodes_meta(root: Path):
    import pandas as pd

    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


def _partials(output: Path) -> list[Path]:
    return [p for p in output.parent.iterdir() if p.name.startswith(f".{output.name}.codig-")]


# ---------------------------------------------------------------------------------------------------------
# from-lerobot
# ---------------------------------------------------------------------------------------------------------


def test_from_lerobot_drops_camera_reads_parquet_only(video_source, tmp_path, no_video_decoding):
    src = _copy_source(video_source, tmp_path)
    shutil.rmtree(src / "videos")  # the conversion must not need (or open) the videos
    out = mo.from_lerobot(tmp_path / "motion", root=src)

    info = json.loads((out / "meta" / "info.json").read_text())
    assert set(info["features"]) == {"observation.state", "action", *mo.BOOKKEEPING_FEATURES}
    assert info["total_episodes"] == len(EP_LENGTHS) and info["total_frames"] == sum(EP_LENGTHS)
    assert info["fps"] == FPS and info["video_path"] is None
    assert not (out / "videos").exists() and not (out / "images").exists()
    assert info["features"]["observation.state"]["names"] == ["j0", "j1", "j2"]

    df = _read_data(out)
    assert set(df.columns) == set(info["features"])
    src_df = _read_data(src)
    for key in ("observation.state", "action", "episode_index", "frame_index", "index", "timestamp"):
        np.testing.assert_array_equal(np.stack(df[key].to_numpy()), np.stack(src_df[key].to_numpy()))
    for ep, arrays in enumerate(video_source["episodes"]):
        rows = df[df["episode_index"] == ep]
        np.testing.assert_array_equal(np.stack(rows["observation.state"].to_numpy()), arrays["state"])
        np.testing.assert_array_equal(np.stack(rows["action"].to_numpy()), arrays["action"])

    # Episode boundaries and per-episode metadata: same, without any camera column left.
    eps, src_eps = _episodes_meta(out), _episodes_meta(src)
    for col in ("episode_index", "length", "dataset_from_index", "dataset_to_index"):
        assert eps[col].tolist() == src_eps[col].tolist()
    assert not [c for c in eps.columns if CAM in c or "environment_state" in c or "reward" in c]
    assert any(c.startswith("stats/observation.state/") for c in eps.columns)

    # Statistics copied, not recomputed: identical to the source's for the kept features.
    stats = json.loads((out / "meta" / "stats.json").read_text())
    src_stats = json.loads((src / "meta" / "stats.json").read_text())
    assert CAM not in stats and "next.reward" not in stats
    assert stats["observation.state"] == src_stats["observation.state"]
    assert stats["action"] == src_stats["action"]

    # The source is untouched and the motion-only dataset trains with delta_timestamps.
    assert (src / "meta" / "info.json").is_file()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(
        "local/motion",
        root=out,
        delta_timestamps={"observation.state": [-0.1, 0.0], "action": [0.0, 0.1, 0.2, 0.3]},
    )
    assert ds.meta.video_keys == [] and ds.meta.camera_keys == []
    item = ds[0]
    assert tuple(item["observation.state"].shape) == (2, 3)
    assert tuple(item["action"].shape) == (4, 2)
    assert item["observation.state_is_pad"].tolist() == [True, False]
    last = ds[EP_LENGTHS[0] - 1]  # last frame of episode 0: future actions padded, not from episode 1
    assert last["action_is_pad"].tolist() == [False, True, True, True]
    np.testing.assert_array_equal(last["action"][0].numpy(), video_source["episodes"][0]["action"][-1])


def test_from_lerobot_keep_and_episode_subset(video_source, tmp_path, no_video_decoding):
    src = _copy_source(video_source, tmp_path)
    out = mo.from_lerobot(
        tmp_path / "subset", root=src, keep=["observation.environment_state"], episodes="0,2"
    )
    info = json.loads((out / "meta" / "info.json").read_text())
    assert set(info["features"]) == {
        "observation.state",
        "observation.environment_state",
        "action",
        *mo.BOOKKEEPING_FEATURES,
    }
    assert info["total_episodes"] == 2 and info["total_frames"] == EP_LENGTHS[0] + EP_LENGTHS[2]
    df = _read_data(out)
    assert sorted(df["episode_index"].unique().tolist()) == [0, 1]  # re-indexed
    rows = df[df["episode_index"] == 1]
    np.testing.assert_array_equal(
        np.stack(rows["observation.environment_state"].to_numpy()), video_source["episodes"][2]["env_state"]
    )
    assert df["index"].tolist() == list(range(len(df)))
    assert not (out / "videos").exists()

    with pytest.raises(MotionDatasetError, match="camera"):
        mo.from_lerobot(tmp_path / "bad", root=src, keep=[CAM])
    assert not (tmp_path / "bad").exists()


def test_from_lerobot_repo_id_from_local_cache(video_source, tmp_path, monkeypatch, no_video_decoding):
    home = tmp_path / "lerobot_home"
    shutil.copytree(video_source["root"], home / "someone" / "video_ds")
    monkeypatch.setenv("HF_LEROBOT_HOME", str(home))
    out = mo.from_lerobot(tmp_path / "from_repo", repo_id="someone/video_ds")
    assert json.loads((out / "meta" / "info.json").read_text())["total_episodes"] == len(EP_LENGTHS)

    with pytest.raises(MotionDatasetError, match="not a LeRobotDataset folder"):
        mo.from_lerobot(tmp_path / "x", root=tmp_path / "nowhere")


@pytest.mark.slow
def test_cli_from_lerobot_hub_cache_offline(video_source, tmp_path):
    """--repo-id resolves a Hub snapshot from the local cache with HF_HUB_OFFLINE=1 (no network)."""
    home = tmp_path / "home"
    repo_dir = home / "hub" / "datasets--someone--video_ds"
    snap = repo_dir / "snapshots" / "0123abcd"
    snap.mkdir(parents=True)
    for sub in ("meta", "data"):  # a cache holding only meta/ and data/ (no videos downloaded)
        shutil.copytree(video_source["root"] / sub, snap / sub)
    (repo_dir / "refs").mkdir()
    (repo_dir / "refs" / "v3.0").write_text("0123abcd")
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(home)}
    cmd = [
        sys.executable,
        "-m",
        "lerobot_codig.data.motion_only",
        "from-lerobot",
        "--repo-id",
        "someone/video_ds",
    ]
    res = subprocess.run(
        [*cmd, "--output", str(tmp_path / "out")], env=env, check=False, capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    assert "3 episodes, 18 frames" in res.stdout
    # Running again refuses to overwrite and says how to.
    res = subprocess.run(
        [*cmd, "--output", str(tmp_path / "out")], env=env, check=False, capture_output=True, text=True
    )
    assert res.returncode == 2
    assert str(tmp_path / "out") in res.stderr and "--overwrite" in res.stderr


# ---------------------------------------------------------------------------------------------------------
# from-files
# ---------------------------------------------------------------------------------------------------------


def _write_episode_files(folder: Path, rng) -> list[dict]:
    folder.mkdir(parents=True, exist_ok=True)
    eps = []
    for _i, length in enumerate((6, 4, 5)):
        eps.append(
            {
                "state": rng.standard_normal((length, 4)),
                "action": rng.uniform(-1, 1, (length, 2)),
            }
        )
    np.savez(folder / "ep_2.npz", state=eps[0]["state"], action=eps[0]["action"], task=np.array("pick"))
    np.save(folder / "ep_10.npy", {"state": eps[1]["state"], "action": eps[1]["action"]}, allow_pickle=True)
    cols = {f"state_{j}": eps[2]["state"][:, j] for j in range(4)}
    cols.update({f"action_{j}": eps[2]["action"][:, j] for j in range(2)})
    import pandas as pd

    pd.DataFrame(cols).to_csv(folder / "ep_11.csv", index=False)
    (folder / "notes.txt").write_text("ignored")
    return eps  # natural order: ep_2, ep_10, ep_11


def test_from_files_happy_path(tmp_path):
    rng = np.random.default_rng(1)
    eps = _write_episode_files(tmp_path / "in", rng)
    out = mo.from_files(
        tmp_path / "in",
        tmp_path / "out",
        fps=20,
        state_names=["x", "y", "z", "g"],
        task="default task",
    )
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/out", root=out)
    assert ds.meta.total_episodes == 3 and ds.meta.fps == 20 and ds.meta.video_keys == []
    assert ds.meta.features["observation.state"]["names"] == ["x", "y", "z", "g"]
    assert ds.meta.features["action"]["names"] == ["action_0", "action_1"]
    assert ds.meta.episodes["length"] == [6, 4, 5]
    df = _read_data(out)
    for i, ep in enumerate(eps):
        rows = df[df["episode_index"] == i]
        np.testing.assert_array_equal(
            np.stack(rows["observation.state"].to_numpy()), ep["state"].astype(np.float32)
        )
        np.testing.assert_array_equal(np.stack(rows["action"].to_numpy()), ep["action"].astype(np.float32))
        np.testing.assert_allclose(rows["timestamp"].to_numpy(), np.arange(len(rows)) / 20, atol=1e-6)
    tasks = [ds.meta.episodes["tasks"][i][0] for i in range(3)]
    assert tasks == ["pick", "default task", "default task"]
    stats = json.loads((out / "meta" / "stats.json").read_text())
    all_state = np.concatenate([e["state"] for e in eps]).astype(np.float32)
    np.testing.assert_allclose(stats["observation.state"]["mean"], all_state.mean(0), rtol=1e-5, atol=1e-6)


def _npz(path: Path, state, action):
    np.savez(path, state=np.asarray(state), action=np.asarray(action))


BAD_INPUTS = {
    "nan": (
        lambda d: (
            _npz(d / "ep_0.npz", np.zeros((5, 3)), np.zeros((5, 2))),
            _npz(d / "ep_1.npz", np.zeros((5, 3)), np.where(np.arange(10).reshape(5, 2) == 7, np.nan, 0.0)),
        ),
        ["ep_1.npz", "'action'", "nan", "frame 3, dim 1", "Fix"],
    ),
    "inf": (
        lambda d: _npz(d / "ep_0.npz", np.full((4, 3), np.inf), np.zeros((4, 2))),
        ["ep_0.npz", "'state'", "inf", "frame 0, dim 0"],
    ),
    "length": (
        lambda d: _npz(d / "ep_0.npz", np.zeros((6, 3)), np.zeros((5, 2))),
        ["ep_0.npz", "'state' has 6 frames", "'action' has 5", "trim"],
    ),
    "dims": (
        lambda d: (
            _npz(d / "a.npz", np.zeros((5, 3)), np.zeros((5, 2))),
            _npz(d / "b.npz", np.zeros((5, 4)), np.zeros((5, 2))),
        ),
        ["b.npz", "'state' has dimension 4", "a.npz has dimension 3", "Fix"],
    ),
    "missing_key": (
        lambda d: np.savez(d / "ep_0.npz", obs=np.zeros((5, 3)), action=np.zeros((5, 2))),
        ["ep_0.npz", "no field 'state'", "['action', 'obs']", "--state-key"],
    ),
    "too_short": (
        lambda d: _npz(d / "ep_0.npz", np.zeros((1, 3)), np.zeros((1, 2))),
        ["ep_0.npz", "1 frames", "minimum of 2", "--min-length"],
    ),
    "csv_text": (
        lambda d: (d / "ep_0.csv").write_text("state_0,action_0\n1.0,0.5\nabc,0.1\n"),
        ["ep_0.csv", "'state_0'", "'abc'", "row 1"],
    ),
    "npy_array": (
        lambda d: np.save(d / "ep_0.npy", np.zeros((5, 3))),
        ["ep_0.npy", "must hold a dict", "(5, 3)"],
    ),
    "empty": (lambda d: None, ["no episode files", ".npz"]),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_from_files_bad_input_messages(tmp_path, case):
    make, expected = BAD_INPUTS[case]
    folder = tmp_path / "in"
    folder.mkdir()
    make(folder)
    with pytest.raises(MotionDatasetError) as err:
        mo.from_files(folder, tmp_path / "out", fps=10)
    for fragment in expected:
        assert fragment in str(err.value), (fragment, str(err.value))
    assert not (tmp_path / "out").exists() and not _partials(tmp_path / "out")


def test_from_files_names_and_fps_checked(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    _npz(folder / "ep.npz", np.zeros((5, 3)), np.zeros((5, 2)))
    with pytest.raises(MotionDatasetError, match="--state-names has 2 names"):
        mo.from_files(folder, tmp_path / "out", fps=10, state_names=["a", "b"])
    with pytest.raises(MotionDatasetError, match="--fps"):
        mo.from_files(folder, tmp_path / "out", fps=0)


def test_cli_from_files(tmp_path, capsys):
    rng = np.random.default_rng(2)
    _write_episode_files(tmp_path / "in", rng)
    args = ["from-files", "--input", str(tmp_path / "in"), "--output", str(tmp_path / "out"), "--fps", "15"]
    assert mo.main([*args, "--task", "t", "--dtype", "float64"]) == 0
    assert "3 episodes, 15 frames at 15 fps" in capsys.readouterr().out
    info = json.loads((tmp_path / "out" / "meta" / "info.json").read_text())
    assert info["features"]["observation.state"]["dtype"] == "float64"
    assert mo.main(args) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--overwrite" in err and str(tmp_path / "out") in err


# ---------------------------------------------------------------------------------------------------------
# Safe writing
# ---------------------------------------------------------------------------------------------------------


def _files_folder(tmp_path: Path, n: int = 3, length: int = 5, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    folder = tmp_path / f"in_{seed}"
    folder.mkdir()
    for i in range(n):
        _npz(folder / f"ep_{i}.npz", rng.standard_normal((length, 3)), rng.standard_normal((length, 2)))
    return folder


def test_overwrite_refused_then_restarts_cleanly(tmp_path):
    out = tmp_path / "out"
    mo.from_files(_files_folder(tmp_path, n=2), out, fps=10)
    with pytest.raises(FileExistsError) as err:
        mo.from_files(_files_folder(tmp_path, n=3, seed=1), out, fps=10)
    assert str(out) in str(err.value) and "--overwrite" in str(err.value)
    assert json.loads((out / "meta" / "info.json").read_text())["total_episodes"] == 2

    mo.from_files(tmp_path / "in_1", out, fps=10, overwrite=True)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 3 and info["total_frames"] == 15
    assert not _partials(out)

    # --overwrite never deletes a folder that is not a dataset.
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "thesis.tex").write_text("x")
    with pytest.raises(FileExistsError, match="not a LeRobot dataset"):
        mo.from_files(tmp_path / "in_1", tmp_path / "precious", fps=10, overwrite=True)
    assert (tmp_path / "precious" / "thesis.tex").is_file()


def test_interrupted_conversion_leaves_no_dataset(tmp_path, monkeypatch):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    folder = _files_folder(tmp_path)
    original = LeRobotDataset.save_episode
    calls = {"n": 0}

    def failing_save_episode(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("simulated crash inside the writer")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(LeRobotDataset, "save_episode", failing_save_episode)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="simulated crash"):
        mo.from_files(folder, out, fps=10)
    assert not out.exists() and not _partials(out)

    # An interrupted --overwrite keeps the previous, complete dataset.
    monkeypatch.setattr(LeRobotDataset, "save_episode", original)
    mo.from_files(folder, out, fps=10)
    before = (out / "meta" / "info.json").read_text()
    calls["n"] = 0
    monkeypatch.setattr(LeRobotDataset, "save_episode", failing_save_episode)
    with pytest.raises(RuntimeError, match="simulated crash"):
        mo.from_files(folder, out, fps=10, overwrite=True)
    assert (out / "meta" / "info.json").read_text() == before and not _partials(out)


def test_stale_partial_folders_removed(tmp_path):
    out = tmp_path / "out"
    dead = tmp_path / ".out.codig-partial-999999999-deadbeef"  # no such pid
    (dead / "meta").mkdir(parents=True)
    (dead / "meta" / "info.json").write_text("{}")
    live = tmp_path / f".out.codig-partial-{os.getpid()}-cafe0123"  # a conversion still running
    live.mkdir()
    mo.from_files(_files_folder(tmp_path), out, fps=10)
    assert not dead.exists() and live.exists()
    assert _looks_done(out)


def test_crash_during_overwrite_swap_restores_previous_dataset(tmp_path):
    out = tmp_path / "out"
    mo.from_files(_files_folder(tmp_path, n=2), out, fps=10)
    moved_aside = tmp_path / ".out.codig-old-999999999-deadbeef"  # killed right after moving it aside
    out.rename(moved_aside)
    assert mo.cleanup_stale_partials(out) == []
    assert not moved_aside.exists()
    assert json.loads((out / "meta" / "info.json").read_text())["total_episodes"] == 2


def _looks_done(path: Path) -> bool:
    return (path / "meta" / "info.json").is_file() and (path / "meta" / "stats.json").is_file()


@pytest.mark.slow
def test_killed_conversion_leaves_partial_that_next_run_removes(tmp_path):
    """A conversion killed with SIGKILL mid-write leaves only a hidden temp folder, removed next run."""
    folder = _files_folder(tmp_path, n=4)
    out = tmp_path / "out"
    script = textwrap.dedent(
        f"""
        import os, signal
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        from lerobot_codig.data import motion_only as mo
        original = LeRobotDataset.save_episode
        calls = []
        def save_episode(self, *a, **k):
            calls.append(1)
            if len(calls) == 3:
                os.kill(os.getpid(), signal.SIGKILL)
            return original(self, *a, **k)
        LeRobotDataset.save_episode = save_episode
        mo.from_files({str(folder)!r}, {str(out)!r}, fps=10)
        """
    )
    res = subprocess.run([sys.executable, "-c", script], check=False, capture_output=True, text=True)
    assert res.returncode == -signal.SIGKILL, res.stderr
    assert not out.exists()
    leftovers = _partials(out)
    assert len(leftovers) == 1 and (leftovers[0] / "meta" / "info.json").is_file()

    mo.from_files(folder, out, fps=10)
    assert not _partials(out) and _looks_done(out)
    assert json.loads((out / "meta" / "info.json").read_text())["total_episodes"] == 4


# ---------------------------------------------------------------------------------------------------------
# Observation specs
# ---------------------------------------------------------------------------------------------------------


def test_obs_spec_parsing_and_selection():
    obs = {
        "observation": np.arange(10.0),
        "desired_goal": {"b": np.array([100.0, 101.0]), "a": np.array([200.0])},
    }
    spec = "observation[:3], observation[7], desired_goal, observation[4,6], observation[::4]"
    np.testing.assert_array_equal(mo.apply_obs_spec(obs, spec), [0, 1, 2, 7, 200, 100, 101, 4, 6, 0, 4, 8])
    assert mo.obs_spec_names(obs, "observation[8:],desired_goal/b[1]") == [
        "observation[8]",
        "observation[9]",
        "desired_goal/b[1]",
    ]
    batched = {k: (np.stack([v, v + 1]) if not isinstance(v, dict) else v) for k, v in obs.items()}
    batched["desired_goal"] = {k: np.stack([v, v]) for k, v in obs["desired_goal"].items()}
    assert mo.apply_obs_spec(batched, "observation[-2:],desired_goal/a", batched=True).tolist() == [
        [8, 9, 200],
        [9, 10, 200],
    ]
    assert mo.apply_obs_spec(np.arange(6.0), "observation[1:3]").tolist() == [1, 2]
    with pytest.raises(
        MotionDatasetError,
        match=r"no key 'goal' under <top> \(keys there: \['desired_goal', 'observation'\]\)",
    ):
        mo.apply_obs_spec(obs, "goal[:2]")
    with pytest.raises(MotionDatasetError, match="not an integer"):
        mo.parse_obs_spec("observation[a:b]")


# ---------------------------------------------------------------------------------------------------------
# from-minari
# ---------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def kitchen_minari(tmp_path_factory) -> Path:
    from lerobot_codig.envs.kitchen import record_kitchen_minari

    root = tmp_path_factory.mktemp("minari")
    return record_kitchen_minari(root, episodes=3, policy="random", seed=0, max_episode_steps=12)


def _minari_episodes(path: Path):
    import minari

    ds = minari.MinariDataset(path / "data")
    return [ds[i] for i in range(ds.total_episodes)]


def _expected_env_state(ep, t):
    goals = ep.observations["desired_goal"]
    return np.concatenate(
        [ep.observations["observation"][:t, 18:]] + [goals[k][:t] for k in sorted(goals)], axis=1
    )


def test_from_minari_kitchen_round_trip(kitchen_minari, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = mo.from_minari(tmp_path / "kitchen", path=kitchen_minari, preset="franka_kitchen")
    ds = LeRobotDataset("local/kitchen", root=out)
    assert ds.meta.fps == 12 and ds.meta.robot_type == "franka"
    assert tuple(ds.meta.features["observation.state"]["shape"]) == (9,)
    assert tuple(ds.meta.features["observation.environment_state"]["shape"]) == (52,)
    assert tuple(ds.meta.features["action"]["shape"]) == (9,)
    episodes = _minari_episodes(kitchen_minari)
    assert ds.meta.total_episodes == len(episodes)
    for i, ep in enumerate(episodes):
        t = len(ep.actions)
        start = ds.meta.episodes[i]["dataset_from_index"]
        assert ds.meta.episodes[i]["length"] == t
        rows = [ds[start + k] for k in range(t)]
        state = np.stack([r["observation.state"].numpy() for r in rows])
        env_state = np.stack([r["observation.environment_state"].numpy() for r in rows])
        action = np.stack([r["action"].numpy() for r in rows])
        np.testing.assert_array_equal(state, ep.observations["observation"][:t, :9].astype(np.float32))
        np.testing.assert_array_equal(env_state, _expected_env_state(ep, t).astype(np.float32))
        np.testing.assert_array_equal(action, ep.actions.astype(np.float32))
        assert rows[0]["task"] == "codig/kitchen/random-v0"


def test_from_minari_float64_is_bit_exact_and_custom_specs(kitchen_minari, tmp_path, monkeypatch):
    out = mo.from_minari(
        tmp_path / "k64",
        dataset_id="codig/kitchen/random-v0",
        minari_root=kitchen_minari.parents[2],
        state_spec="observation[:9]",
        env_state_spec="",
        dtype="float64",
        episodes="0,2",
        task="kitchen",
    )
    info = json.loads((out / "meta" / "info.json").read_text())
    assert set(info["features"]) == {"observation.state", "action", *mo.BOOKKEEPING_FEATURES}
    assert info["fps"] == 12  # read from the recovered FrankaKitchen-v1 env
    df = _read_data(out)
    episodes = _minari_episodes(kitchen_minari)
    for new_idx, ep in zip((0, 1), (episodes[0], episodes[2]), strict=True):
        rows = df[df["episode_index"] == new_idx]
        t = len(ep.actions)
        np.testing.assert_array_equal(
            np.stack(rows["observation.state"].to_numpy()), ep.observations["observation"][:t, :9]
        )
        np.testing.assert_array_equal(np.stack(rows["action"].to_numpy()), ep.actions)

    with pytest.raises(MotionDatasetError, match="no key 'robot'"):
        mo.from_minari(tmp_path / "bad", path=kitchen_minari, state_spec="robot[:9]", fps=12)
    with pytest.raises(MotionDatasetError, match="not in the local folder"):
        mo.from_minari(
            tmp_path / "bad",
            dataset_id="D4RL/kitchen/complete-v2",
            minari_root=tmp_path,
            preset="franka_kitchen",
        )
    assert not (tmp_path / "bad").exists()


def test_cli_from_minari(kitchen_minari, tmp_path, capsys):
    args = [
        "from-minari",
        "--path",
        str(kitchen_minari),
        "--preset",
        "franka_kitchen",
        "--output",
        str(tmp_path / "o"),
    ]
    assert mo.main(args) == 0
    assert "3 episodes, 36 frames at 12 fps" in capsys.readouterr().out
