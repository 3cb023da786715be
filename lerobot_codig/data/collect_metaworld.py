"""Collect MetaWorld scripted-expert demonstrations into a LeRobotDataset (v3).

MetaWorld's scripted expert (``metaworld.policies``, LeRobot's ``TASK_POLICY_MAPPING``) is run through
the same wrapper semantics as ``lerobot-eval --env.type=metaworld_fast`` (or LeRobot's own
``--env.type=metaworld`` with ``--env-backend stock``): ``observation.state`` = ``agent_pos`` =
``raw_obs[:4]``, ``action`` in ``[-1, 1]^4``, an episode ends on ``info["success"]`` or after
``max_steps``, fps 80, and every frame's ``task`` is LeRobot's task description.

Modes
-----
- ``visual``: ``observation.image`` (camera ``corner2``, ``image_size`` square, stored as video by
  default) + ``observation.state`` + ``action``: the paired visual demonstrations.
- ``motion``: ``observation.state`` + ``action`` only. The env is built with ``obs_type="agent_pos"``
  and never renders (no GL context is created), so a motion demo costs a small fraction of a visual one.
- ``both`` (CLI): a visual dataset at ``--root`` and a motion dataset at ``--motion-root``, then prints
  the per-episode and per-step cost ratio.

Seed convention (episode ``i`` of a run uses seed ``seed_start + i``)
--------------------------------------------------------------------
``lerobot-eval`` (and ``lerobot-train``'s periodic eval) seeds episodes with
``env.reset(seed=range(start_seed + b * batch_size, start_seed + (b + 1) * batch_size))`` for batch
``b``, i.e. the seeds ``start_seed, start_seed + 1, ...`` with ``start_seed = --seed`` (default 1000).
The seed line is split into disjoint ranges:

- ``[VISUAL_DEMO_SEED_START, VISUAL_DEMO_SEED_END) = [0, 1000)``: visual demonstrations;
- ``[EVAL_SEED_START, EVAL_SEED_END) = [1000, 100000)``: reserved for evaluation; keep
  ``lerobot-eval --seed`` >= 1000 and ``--seed + n_episodes`` (rounded up to whole batches) <= 100000;
- ``[MOTION_DEMO_SEED_START, MAX_SEED] = [100000, 2**32 - 1]``: motion-only demonstrations.

The collector refuses demo seeds inside the evaluation range, so demo and eval seeds are disjoint by
construction; :func:`assert_disjoint_seeds` and :func:`lerobot_eval_seeds` check a concrete pair.

Writing is atomic: the dataset is written to a hidden sibling folder and renamed to ``root`` only after
``finalize()`` succeeded. An existing ``root`` is refused unless ``overwrite=True`` (``--overwrite``).
A ``collection_summary.json`` (counts, seeds, timings) is written next to ``meta/``.

Example::

    codig-collect-metaworld --task box-close-v3 --mode both --episodes 10 --motion-episodes 100 \\
        --root data/box_close_visual --repo-id local/box_close_visual --only-successful
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import time
import uuid
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from lerobot_codig.envs.metaworld_fast import (  # noqa: E402
    DEFAULT_EPISODE_LENGTH,
    DEFAULT_IMAGE_SIZE,
    METAWORLD_FPS,
    RENDER_QUALITIES,
    MetaworldFastEnv,
    expert_policy_for,
    validate_task_name,
)

# ---- seed convention ---------------------------------------------------------------------------

VISUAL_DEMO_SEED_START = 0
VISUAL_DEMO_SEED_END = 1000  # exclusive
EVAL_SEED_START = 1000  # LeRobot's default --seed for lerobot-eval and lerobot-train
EVAL_SEED_END = 100_000  # exclusive
MOTION_DEMO_SEED_START = 100_000
MAX_SEED = 2**32 - 1  # numpy's seeding limit

MODES = ("visual", "motion")
ENV_BACKENDS = ("fast", "stock")
STOCK_IMAGE_SIZE = 480  # LeRobot's built-in metaworld env always renders 480x480 with the model defaults
DEFAULT_SEED_START = {"visual": VISUAL_DEMO_SEED_START, "motion": MOTION_DEMO_SEED_START}

STATE_NAMES = ["hand_x", "hand_y", "hand_z", "gripper"]
ACTION_NAMES = ["dx", "dy", "dz", "gripper"]
SUMMARY_FILENAME = "collection_summary.json"

__all__ = [
    "EVAL_SEED_END",
    "EVAL_SEED_START",
    "MAX_SEED",
    "MOTION_DEMO_SEED_START",
    "VISUAL_DEMO_SEED_END",
    "VISUAL_DEMO_SEED_START",
    "assert_disjoint_seeds",
    "collect_metaworld",
    "compare_costs",
    "dataset_features",
    "lerobot_eval_seeds",
    "main",
    "validate_demo_seeds",
]


def lerobot_eval_seeds(
    start_seed: int = EVAL_SEED_START, n_episodes: int = 1, batch_size: int = 1
) -> list[int]:
    """The seeds ``lerobot-eval --seed=start_seed --eval.n_episodes=n --eval.batch_size=b`` resets with.

    LeRobot runs ``ceil(n / b)`` batches and seeds batch ``k`` with ``range(start + k*b, start + (k+1)*b)``.
    """
    if n_episodes <= 0 or batch_size <= 0:
        raise ValueError(f"n_episodes={n_episodes} and batch_size={batch_size} must be positive.")
    n_batches = math.ceil(n_episodes / batch_size)
    return list(range(start_seed, start_seed + n_batches * batch_size))


def assert_disjoint_seeds(demo_seeds: Iterable[int], eval_seeds: Iterable[int]) -> None:
    """Raise ``ValueError`` if any demonstration seed is also an evaluation seed."""
    overlap = sorted({int(s) for s in demo_seeds} & {int(s) for s in eval_seeds})
    if overlap:
        shown = ", ".join(map(str, overlap[:10])) + (" ..." if len(overlap) > 10 else "")
        raise ValueError(
            f"{len(overlap)} demonstration seed(s) are also evaluation seeds: {shown}. Fix: collect demos "
            f"with seeds outside [{EVAL_SEED_START}, {EVAL_SEED_END}) (visual from {VISUAL_DEMO_SEED_START}, "
            f"motion from {MOTION_DEMO_SEED_START}) and evaluate with lerobot-eval --seed >= {EVAL_SEED_START}."
        )


def validate_demo_seeds(seed_start: int, n_seeds: int, field_name: str = "seed_start") -> list[int]:
    """The demo seeds ``seed_start .. seed_start + n_seeds - 1``; raise if any is out of range or reserved."""
    if isinstance(seed_start, bool) or not isinstance(seed_start, int) or seed_start < 0:
        raise ValueError(
            f"{field_name}={seed_start!r} is invalid: seeds are non-negative integers. "
            f"Fix: pass {VISUAL_DEMO_SEED_START} (visual) or {MOTION_DEMO_SEED_START} (motion)."
        )
    last = seed_start + n_seeds - 1
    if last > MAX_SEED:
        raise ValueError(f"{field_name}={seed_start} with {n_seeds} seeds goes past MAX_SEED={MAX_SEED}.")
    if seed_start < EVAL_SEED_END and last >= EVAL_SEED_START:
        raise ValueError(
            f"{field_name}={seed_start} with up to {n_seeds} episode seed(s) ({seed_start}..{last}) overlaps "
            f"the evaluation seeds [{EVAL_SEED_START}, {EVAL_SEED_END}) that lerobot-eval uses. Fix: pass "
            f"{field_name} and episode counts that keep every demo seed below {EVAL_SEED_START} or at/above "
            f"{EVAL_SEED_END} (e.g. {field_name}={MOTION_DEMO_SEED_START})."
        )
    return list(range(seed_start, last + 1))


# ---- validation --------------------------------------------------------------------------------


def _positive_int(name: str, value: Any, example: int, flag: str | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(
            f"{name}={value!r} is invalid: it must be a positive integer. "
            f"Fix: pass {flag or '--' + name.replace('_', '-')} {example} (or any integer >= 1)."
        )
    return value


def _resolve_settings(
    mode: str,
    env_backend: str,
    image_size: int | None,
    render_quality: str | None,
) -> tuple[int | None, str | None]:
    if mode not in MODES:
        raise ValueError(f"mode={mode!r} is invalid. Fix: use one of {list(MODES)}.")
    if env_backend not in ENV_BACKENDS:
        raise ValueError(f"env_backend={env_backend!r} is invalid. Fix: use one of {list(ENV_BACKENDS)}.")
    if render_quality is not None and render_quality not in RENDER_QUALITIES:
        raise ValueError(
            f"render_quality={render_quality!r} is invalid. Fix: use one of {list(RENDER_QUALITIES)}."
        )
    if image_size is not None:
        _positive_int("image_size", image_size, DEFAULT_IMAGE_SIZE)
    if env_backend == "stock":
        if image_size not in (None, STOCK_IMAGE_SIZE):
            raise ValueError(
                f"image_size={image_size} is not available with env_backend='stock': LeRobot's built-in "
                f"metaworld env always renders {STOCK_IMAGE_SIZE}x{STOCK_IMAGE_SIZE}. Fix: drop --image-size "
                f"or use --env-backend fast."
            )
        if render_quality not in (None, "default"):
            raise ValueError(
                f"render_quality={render_quality!r} is not available with env_backend='stock' (it renders "
                f"with the model defaults). Fix: drop --render-quality or use --env-backend fast."
            )
        image_size, render_quality = STOCK_IMAGE_SIZE, "default"
    else:
        image_size = DEFAULT_IMAGE_SIZE if image_size is None else image_size
        render_quality = "fast" if render_quality is None else render_quality
    if mode == "motion":  # never renders
        return None, None
    return image_size, render_quality


def _check_root(root: Path, overwrite: bool) -> None:
    if root.exists() and not overwrite:
        raise FileExistsError(
            f"root={str(root)!r} already exists; refusing to write over it. "
            f"Fix: pass --overwrite (overwrite=True) to replace it, or choose another --root."
        )
    if root.exists() and not root.is_dir():
        raise FileExistsError(f"root={str(root)!r} exists and is not a folder. Fix: choose another --root.")


# ---- dataset features --------------------------------------------------------------------------


def dataset_features(mode: str, image_size: int | None = None, use_videos: bool = True) -> dict[str, dict]:
    """LeRobotDataset feature spec for ``mode`` (``visual``: image + state + action; ``motion``: no image)."""
    from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE

    features: dict[str, dict] = {
        OBS_STATE: {"dtype": "float32", "shape": (4,), "names": list(STATE_NAMES)},
        ACTION: {"dtype": "float32", "shape": (4,), "names": list(ACTION_NAMES)},
    }
    if mode == "visual":
        if image_size is None:
            raise ValueError("image_size is required for mode='visual'.")
        features[OBS_IMAGE] = {
            "dtype": "video" if use_videos else "image",
            "shape": (image_size, image_size, 3),
            "names": ["height", "width", "channels"],
        }
    return features


# ---- env construction --------------------------------------------------------------------------


def _make_env(
    task: str, mode: str, env_backend: str, image_size: int | None, render_quality: str | None, max_steps: int
):
    if mode == "motion":
        return MetaworldFastEnv(task, obs_type="agent_pos", episode_length=max_steps)
    if env_backend == "stock":
        from lerobot.envs.metaworld import MetaworldEnv as StockMetaworldEnv

        class _StockWithRawObs(StockMetaworldEnv):
            """LeRobot's env, untouched, that also keeps the raw observation the expert needs."""

            def _format_raw_obs(self, raw_obs):
                self.last_raw_obs = np.array(raw_obs, dtype=np.float64, copy=True)
                return super()._format_raw_obs(raw_obs)

        return _StockWithRawObs(task, obs_type="pixels_agent_pos")
    return MetaworldFastEnv(
        task,
        obs_type="pixels_agent_pos",
        image_size=image_size,
        render_quality=render_quality,
        episode_length=max_steps,
    )


def _run_expert_episode(env, expert, seed: int, max_steps: int, visual: bool) -> dict[str, Any]:
    """One expert episode; frames are kept in memory so a failed episode costs no disk writes."""
    t0 = time.perf_counter()
    env_s = 0.0
    obs, _ = env.reset(seed=seed)
    env_s += time.perf_counter() - t0
    states, actions, images = [], [], []
    success = False
    for _ in range(max_steps):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")
            action = np.clip(np.asarray(expert.get_action(env.last_raw_obs), dtype=np.float32), -1.0, 1.0)
        states.append(np.asarray(obs["agent_pos"], dtype=np.float32).copy())
        actions.append(action)
        if visual:
            images.append(obs["pixels"])
        ts = time.perf_counter()
        obs, _reward, terminated, truncated, info = env.step(action)
        env_s += time.perf_counter() - ts
        if info.get("is_success", False):
            success = True
        if terminated or truncated:
            break
    return {
        "seed": seed,
        "success": success,
        "states": states,
        "actions": actions,
        "images": images,
        "rollout_s": time.perf_counter() - t0,
        "env_s": env_s,
    }


# ---- atomic folder handling ---------------------------------------------------------------------


def _sibling(root: Path, tag: str) -> Path:
    return root.parent / f".{root.name}.{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _commit(tmp: Path, root: Path, overwrite: bool) -> None:
    if root.exists():
        if not overwrite:
            raise FileExistsError(
                f"root={str(root)!r} appeared while collecting; refusing to write over it. "
                f"Fix: pass --overwrite or choose another --root. The new data is left in {str(tmp)!r}."
            )
        old = _sibling(root, "old")
        root.rename(old)
        tmp.rename(root)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(root)


# ---- main API ----------------------------------------------------------------------------------


def collect_metaworld(
    root: str | Path,
    repo_id: str,
    task: str = "box-close-v3",
    episodes: int = 10,
    mode: str = "visual",
    seed_start: int | None = None,
    image_size: int | None = None,
    render_quality: str | None = None,
    env_backend: str = "fast",
    only_successful: bool = False,
    max_attempts: int | None = None,
    max_steps: int = DEFAULT_EPISODE_LENGTH,
    overwrite: bool = False,
    use_videos: bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """Run MetaWorld's scripted expert and write a LeRobotDataset v3 at ``root`` (atomically).

    Args:
        root: dataset folder; must not exist unless ``overwrite``.
        repo_id: the dataset's repo id (e.g. ``local/box_close_visual``); nothing is pushed.
        task: MetaWorld task name (``metaworld-`` prefix allowed).
        episodes: number of episodes to save (successful ones if ``only_successful``).
        mode: ``"visual"`` (image + state + action) or ``"motion"`` (state + action, no rendering).
        seed_start: episode ``i`` uses seed ``seed_start + i``; default ``VISUAL_DEMO_SEED_START`` (visual)
            or ``MOTION_DEMO_SEED_START`` (motion). Seeds in the evaluation range are refused.
        image_size, render_quality: camera image side and ``"fast"``/``"default"``; defaults 96/``fast``
            (fast backend) or 480/``default`` (stock backend, which allows nothing else). Unused in motion.
        env_backend: ``"fast"`` (``metaworld_fast`` env) or ``"stock"`` (LeRobot's built-in env rendering).
            Motion mode never renders, so it always uses the fast env with ``obs_type="agent_pos"``.
        only_successful: keep trying the next seeds until ``episodes`` successful ones, at most
            ``max_attempts`` (default ``3 * episodes + 10``) seeds in total; failures are counted.
        max_steps: per-episode step cap (default 500, MetaWorld's horizon).
        overwrite: replace an existing ``root``.
        use_videos: store ``observation.image`` as MP4 video (else PNG images).
        progress: show a tqdm bar.

    Returns:
        A summary dict: ``episodes`` (saved), ``frames``, ``successes``, ``failed``, ``attempts``,
        ``seeds``, ``failed_seeds``, ``episode_lengths``, timings (``wall_s_per_episode``,
        ``wall_ms_per_step``, ``env_step_ms``, ``total_s``, ``finalize_s``) and the settings used.
    """
    # ---- fail early, before any simulator or file work
    task_name = validate_task_name(task)
    if not isinstance(repo_id, str) or not repo_id.strip():
        raise ValueError(f"repo_id={repo_id!r} is invalid. Fix: pass --repo-id local/<name>.")
    _positive_int("episodes", episodes, 10)
    _positive_int("max_steps", max_steps, DEFAULT_EPISODE_LENGTH)
    image_size, render_quality = _resolve_settings(mode, env_backend, image_size, render_quality)
    if max_attempts is None:
        max_attempts = 3 * episodes + 10 if only_successful else episodes
    _positive_int("max_attempts", max_attempts, 3 * episodes + 10)
    if max_attempts < episodes:
        raise ValueError(
            f"max_attempts={max_attempts} is smaller than episodes={episodes}. "
            f"Fix: pass --max-attempts >= {episodes} or drop it."
        )
    if seed_start is None:
        seed_start = DEFAULT_SEED_START[mode]
    candidate_seeds = validate_demo_seeds(seed_start, max_attempts)
    root = Path(root).expanduser().absolute()
    _check_root(root, overwrite)

    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE
    from tqdm.auto import tqdm

    visual = mode == "visual"
    features = dataset_features(mode, image_size, use_videos)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = _sibling(root, "partial")
    t_start = time.perf_counter()
    env = _make_env(task_name, mode, env_backend, image_size, render_quality, max_steps)
    expert = expert_policy_for(task_name)
    task_description = env.task_description
    env._ensure_env()  # build the simulator (MT1 task sampling, ~2 s) outside the per-episode timings

    saved: list[dict] = []
    failed_seeds: list[int] = []
    unsuccessful_saved = 0
    attempts = 0
    rollout_s = save_s = env_s = 0.0
    steps_total = 0
    ds = None
    try:
        ds = LeRobotDataset.create(
            repo_id=repo_id,
            fps=METAWORLD_FPS,
            features=features,
            root=tmp,
            robot_type="sawyer",
            use_videos=use_videos,
        )
        bar = tqdm(total=episodes, desc=f"{mode} {task_name}", unit="ep", disable=not progress)
        try:
            for seed in candidate_seeds:
                if len(saved) >= episodes:
                    break
                attempts += 1
                ep = _run_expert_episode(env, expert, seed, max_steps, visual)
                rollout_s += ep["rollout_s"]
                env_s += ep["env_s"]
                steps_total += len(ep["actions"])
                if not ep["success"]:
                    failed_seeds.append(seed)
                    if only_successful:
                        bar.set_postfix(failed=len(failed_seeds))
                        continue
                    unsuccessful_saved += 1
                ts = time.perf_counter()
                for i in range(len(ep["actions"])):
                    frame = {OBS_STATE: ep["states"][i], ACTION: ep["actions"][i], "task": task_description}
                    if visual:
                        frame[OBS_IMAGE] = ep["images"][i]
                    ds.add_frame(frame)
                ds.save_episode()
                save_s += time.perf_counter() - ts
                saved.append({"seed": seed, "length": len(ep["actions"]), "success": ep["success"]})
                bar.update(1)
                bar.set_postfix(failed=len(failed_seeds))
        finally:
            bar.close()
        if not saved:
            raise RuntimeError(
                f"No episode was collected for task={task_name!r}: all {attempts} expert episodes failed "
                f"within max_steps={max_steps}. Fix: raise --max-steps or --max-attempts, or drop --only-successful."
            )
        tf = time.perf_counter()
        ds.finalize()
        finalize_s = time.perf_counter() - tf
        images_dir = tmp / "images"  # LeRobot's temporary PNG folder, left empty once videos are encoded
        if images_dir.is_dir() and not any(p.is_file() for p in images_dir.rglob("*")):
            shutil.rmtree(images_dir)
        total_s = time.perf_counter() - t_start
        n_frames = sum(e["length"] for e in saved)
        summary: dict[str, Any] = {
            "mode": mode,
            "task": task_name,
            "task_description": task_description,
            "repo_id": repo_id,
            "root": str(root),
            "env_backend": env_backend if visual else "fast (agent_pos, no rendering)",
            "image_size": image_size,
            "render_quality": render_quality,
            "use_videos": bool(use_videos and visual),
            "fps": METAWORLD_FPS,
            "max_steps": max_steps,
            "requested": episodes,
            "episodes": len(saved),
            "frames": n_frames,
            "successes": sum(e["success"] for e in saved),
            "failed": len(failed_seeds),
            "failed_saved": unsuccessful_saved,
            "attempts": attempts,
            "seeds": [e["seed"] for e in saved],
            "failed_seeds": failed_seeds,
            "episode_lengths": [e["length"] for e in saved],
            # cost of the data: rollout (sim + render + expert) plus writing the episode (PNG/video)
            "wall_s_per_episode": (rollout_s + save_s) / attempts,
            "wall_ms_per_step": 1000.0 * (rollout_s + save_s) / max(1, steps_total),
            "env_step_ms": 1000.0 * env_s / max(1, steps_total),
            "rollout_s": rollout_s,
            "save_s": save_s,
            "finalize_s": finalize_s,
            "total_s": total_s,
        }
        (tmp / SUMMARY_FILENAME).write_text(json.dumps(summary, indent=2))
        _commit(tmp, root, overwrite)
    except BaseException:
        if ds is not None:  # close LeRobot's writers first, or their __del__ would write into tmp again
            with contextlib.suppress(Exception):
                ds.finalize()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        env.close()
    if len(saved) < episodes:
        warnings.warn(
            f"Only {len(saved)}/{episodes} successful episodes within max_attempts={max_attempts} "
            f"({len(failed_seeds)} failed). Fix: raise --max-attempts or --max-steps.",
            stacklevel=2,
        )
    return summary


def compare_costs(visual: dict[str, Any], motion: dict[str, Any]) -> dict[str, float]:
    """Visual-over-motion cost ratios from two :func:`collect_metaworld` summaries."""
    return {
        "visual_s_per_episode": visual["wall_s_per_episode"],
        "motion_s_per_episode": motion["wall_s_per_episode"],
        "ratio_per_episode": visual["wall_s_per_episode"] / max(motion["wall_s_per_episode"], 1e-12),
        "visual_ms_per_step": visual["wall_ms_per_step"],
        "motion_ms_per_step": motion["wall_ms_per_step"],
        "ratio_per_step": visual["wall_ms_per_step"] / max(motion["wall_ms_per_step"], 1e-12),
        "visual_env_step_ms": visual["env_step_ms"],
        "motion_env_step_ms": motion["env_step_ms"],
    }


# ---- CLI ---------------------------------------------------------------------------------------


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="codig-collect-metaworld",
        description="Collect MetaWorld scripted-expert demos into a LeRobotDataset v3.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--root", required=True, help="dataset folder (visual one in --mode both)")
    p.add_argument("--repo-id", required=True, help="dataset repo id, e.g. local/box_close_visual")
    p.add_argument("--task", default="box-close-v3")
    p.add_argument("--mode", choices=["visual", "motion", "both"], default="visual")
    p.add_argument("--episodes", type=int, default=10, help="episodes to save")
    p.add_argument(
        "--seed-start",
        type=int,
        default=None,
        help=f"first seed (default {VISUAL_DEMO_SEED_START} visual, {MOTION_DEMO_SEED_START} motion)",
    )
    p.add_argument(
        "--image-size", type=int, default=None, help=f"default {DEFAULT_IMAGE_SIZE} (fast), 480 (stock)"
    )
    p.add_argument(
        "--render-quality",
        choices=list(RENDER_QUALITIES),
        default=None,
        help="default fast (fast backend), default (stock)",
    )
    p.add_argument("--env-backend", choices=list(ENV_BACKENDS), default="fast")
    p.add_argument("--only-successful", action="store_true", help="retry next seeds until N successes")
    p.add_argument("--max-attempts", type=int, default=None, help="seed cap with --only-successful (3N+10)")
    p.add_argument("--max-steps", type=int, default=DEFAULT_EPISODE_LENGTH, help="per-episode step cap")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --root")
    p.add_argument("--no-video", action="store_true", help="store images as PNG instead of MP4")
    p.add_argument("--motion-root", default=None, help="--mode both: motion dataset folder (<root>_motion)")
    p.add_argument("--motion-repo-id", default=None, help="--mode both: motion repo id (<repo-id>_motion)")
    p.add_argument(
        "--motion-episodes", type=int, default=None, help="--mode both: motion episodes (--episodes)"
    )
    p.add_argument(
        "--motion-seed-start",
        type=int,
        default=None,
        help=f"--mode both: first motion seed ({MOTION_DEMO_SEED_START})",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _print_summary(s: dict[str, Any]) -> None:
    print(
        f"[{s['mode']}] {s['episodes']}/{s['requested']} episodes, {s['frames']} frames, "
        f"{s['successes']} successful, {s['failed']} failed ({s['attempts']} attempts) -> {s['root']}\n"
        f"[{s['mode']}] {s['wall_s_per_episode']:.3f} s/episode, {s['wall_ms_per_step']:.2f} ms/step "
        f"(env step {s['env_step_ms']:.2f} ms), total {s['total_s']:.1f} s"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    common = {
        "task": args.task,
        "image_size": args.image_size,
        "render_quality": args.render_quality,
        "env_backend": args.env_backend,
        "only_successful": args.only_successful,
        "max_attempts": args.max_attempts,
        "max_steps": args.max_steps,
        "overwrite": args.overwrite,
        "use_videos": not args.no_video,
        "progress": not args.quiet,
    }
    try:
        if args.mode in MODES:
            summary = collect_metaworld(
                root=args.root,
                repo_id=args.repo_id,
                episodes=args.episodes,
                mode=args.mode,
                seed_start=args.seed_start,
                **common,
            )
            _print_summary(summary)
            return 0
        # both: validate the motion run's inputs before spending time on the visual one
        motion_root = args.motion_root or f"{str(args.root).rstrip('/')}_motion"
        motion_repo_id = args.motion_repo_id or f"{args.repo_id}_motion"
        motion_episodes = args.episodes if args.motion_episodes is None else args.motion_episodes
        _positive_int("motion_episodes", motion_episodes, 100)
        _check_root(Path(motion_root).expanduser().absolute(), args.overwrite)
        validate_demo_seeds(
            MOTION_DEMO_SEED_START if args.motion_seed_start is None else args.motion_seed_start,
            motion_episodes,
            field_name="motion_seed_start",
        )
        visual = collect_metaworld(
            root=args.root,
            repo_id=args.repo_id,
            episodes=args.episodes,
            mode="visual",
            seed_start=args.seed_start,
            **common,
        )
        _print_summary(visual)
        motion = collect_metaworld(
            root=motion_root,
            repo_id=motion_repo_id,
            episodes=motion_episodes,
            mode="motion",
            seed_start=args.motion_seed_start,
            **common,
        )
        _print_summary(motion)
        c = compare_costs(visual, motion)
        print(
            f"visual/motion cost: {c['ratio_per_episode']:.1f}x per episode "
            f"({c['visual_s_per_episode']:.3f} s vs {c['motion_s_per_episode']:.3f} s), "
            f"{c['ratio_per_step']:.1f}x per step ({c['visual_ms_per_step']:.2f} ms vs "
            f"{c['motion_ms_per_step']:.2f} ms)"
        )
        return 0
    except (ValueError, FileExistsError) as err:
        parser.error(str(err))  # exits with status 2 and the message on stderr
    except RuntimeError as err:
        print(f"codig-collect-metaworld: error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
