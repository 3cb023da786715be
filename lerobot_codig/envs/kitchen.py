"""Franka Kitchen (gymnasium-robotics ``FrankaKitchen-v1``) as a LeRobot env type: ``--env.type=franka_kitchen``.

State-based, as in the D4RL kitchen benchmark:

- ``observation.state`` (env key ``agent_pos``): the robot's 9 joint positions, ``observation[:9]`` of the
  59-d kitchen observation (spec :data:`KITCHEN_STATE_SPEC`).
- ``observation.environment_state`` (env key ``environment_state``): object positions and velocities
  (``observation[18:]``, 41 dims) followed by the goal of every task to complete (``desired_goal``, leaves in
  sorted task order; 11 dims for the default tasks): 52 dims (spec :data:`KITCHEN_ENV_STATE_SPEC`).
- ``action``: 9 joint velocities in [-1, 1].

The same specs are what ``codig-motion-dataset from-minari --preset franka_kitchen`` uses, so a D4RL kitchen
dataset converted from Minari has exactly the features this env produces.

Default tasks: the D4RL ``complete`` set (microwave, kettle, light switch, slide cabinet). Each step's
``info`` has ``is_success`` (all tasks done; what LeRobot counts as success), ``n_subtasks_completed``,
``n_subtasks`` and ``subtasks_completed``. The reward of a step is the number of subtasks completed in that
step (each task counts once), so an episode's return is its number of completed subtasks: ``lerobot-eval``
writes it per episode as ``per_task[*].metrics.sum_rewards`` and its mean as ``overall.avg_sum_reward`` in
``eval_info.json`` (LeRobot's eval ignores other info keys). :func:`mean_completed_subtasks` reads it back.

Rendering (``lerobot-eval`` always records videos of the first episodes) uses MuJoCo offscreen rendering;
on a machine without a display ``MUJOCO_GL=egl`` is set if ``MUJOCO_GL`` is unset. ``fast_render`` turns off
shadows and multisampling (0.6 s -> 45 ms per frame on a CPU). ``--env.render_mode=null`` skips rendering
(videos are black frames).

:func:`record_kitchen_minari` writes a small local Minari dataset of Kitchen episodes (random or scripted
actions). It is a **test fixture**: the real D4RL kitchen data is a Minari download, which this machine
cannot reach; a user who has downloaded it converts it with ``codig-motion-dataset from-minari``.
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_codig.data.motion_only import apply_obs_spec, obs_spec_names, parse_obs_spec

logger = logging.getLogger(__name__)

KITCHEN_GYM_ID = "FrankaKitchen-v1"
KITCHEN_COMPLETE_TASKS: tuple[str, ...] = ("microwave", "kettle", "light switch", "slide cabinet")
KITCHEN_STATE_SPEC = "observation[:9]"
KITCHEN_ENV_STATE_SPEC = "observation[18:],desired_goal"
KITCHEN_FPS = 12  # FrankaKitchen-v1: dt = 0.08 s, metadata render_fps = 12
KITCHEN_OBS_DIM = 59
KITCHEN_ACTION_DIM = 9
# Goal sizes of gymnasium_robotics.envs.franka_kitchen.kitchen_env.OBS_ELEMENT_GOALS (checked by the tests),
# kept here so the config can size its features without importing MuJoCo.
KITCHEN_TASK_GOAL_DIMS: dict[str, int] = {
    "bottom burner": 2,
    "top burner": 2,
    "light switch": 2,
    "slide cabinet": 1,
    "hinge cabinet": 2,
    "microwave": 1,
    "kettle": 7,
}
_TASK_PHRASES = {
    "bottom burner": "turn on the bottom burner",
    "top burner": "turn on the top burner",
    "light switch": "turn on the light switch",
    "slide cabinet": "open the slide cabinet",
    "hinge cabinet": "open the hinge cabinet",
    "microwave": "open the microwave",
    "kettle": "move the kettle to the top left burner",
}


def _check_tasks(tasks: Sequence[str]) -> list[str]:
    tasks = list(tasks)
    unknown = [t for t in tasks if t not in KITCHEN_TASK_GOAL_DIMS]
    if unknown or not tasks:
        raise ValueError(
            f"franka_kitchen: unknown tasks_to_complete {unknown or tasks}; choose from "
            f"{list(KITCHEN_TASK_GOAL_DIMS)}."
        )
    if len(set(tasks)) != len(tasks):
        raise ValueError(f"franka_kitchen: tasks_to_complete has duplicates: {tasks}.")
    return tasks


def kitchen_template_obs(tasks: Sequence[str] = KITCHEN_COMPLETE_TASKS) -> dict[str, Any]:
    """A zero observation with the structure of ``FrankaKitchen-v1``'s (to size features without MuJoCo)."""
    goals = {t: np.zeros(KITCHEN_TASK_GOAL_DIMS[t]) for t in tasks}
    return {
        "observation": np.zeros(KITCHEN_OBS_DIM),
        "achieved_goal": {t: g.copy() for t, g in goals.items()},
        "desired_goal": goals,
    }


def kitchen_task_description(tasks: Sequence[str]) -> str:
    return ", ".join(_TASK_PHRASES[t] for t in tasks)


def completed_subtasks(
    achieved_goal: dict[str, np.ndarray], tasks: Sequence[str] = KITCHEN_COMPLETE_TASKS
) -> list[str]:
    """Tasks whose joints are within the kitchen's completion threshold (0.3, L2) of their goal.

    Same rule as ``KitchenEnv.compute_reward``; usable on any achieved-goal dict (e.g. from a dataset).
    """
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import BONUS_THRESH, OBS_ELEMENT_GOALS

    return [
        t for t in tasks if np.linalg.norm(np.asarray(achieved_goal[t]) - OBS_ELEMENT_GOALS[t]) < BONUS_THRESH
    ]


def count_completed_subtasks(infos: Sequence[dict] | dict) -> int:
    """Completed subtasks of one episode from its step infos (or the last info): the count in the last one."""
    info = infos if isinstance(infos, dict) else infos[-1]
    if "n_subtasks_completed" in info:
        return int(np.asarray(info["n_subtasks_completed"]).reshape(-1)[0])
    return len(info.get("episode_task_completions", []))


def mean_completed_subtasks(eval_info: dict | str | Path) -> float:
    """Mean number of completed subtasks per episode from ``lerobot-eval``'s ``eval_info.json`` (dict or path).

    The env's reward counts newly completed subtasks, so each episode's ``sum_reward`` is its subtask count.
    """
    if not isinstance(eval_info, dict):
        import json

        eval_info = json.loads(Path(eval_info).read_text())
    counts = [c for task in eval_info.get("per_task", []) for c in task["metrics"]["sum_rewards"]]
    if not counts:
        return float(eval_info["overall"]["avg_sum_reward"])
    return float(np.mean(counts))


def _headless() -> bool:
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class FrankaKitchenLeRobotEnv(gym.Env):
    """``FrankaKitchen-v1`` with LeRobot's observation keys (``agent_pos``, ``environment_state``).

    The MuJoCo env is built lazily (first ``reset``), so vector-env workers each build their own.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": KITCHEN_FPS}

    def __init__(
        self,
        tasks_to_complete: Sequence[str] = KITCHEN_COMPLETE_TASKS,
        episode_length: int = 280,
        state_spec: str = KITCHEN_STATE_SPEC,
        env_state_spec: str = KITCHEN_ENV_STATE_SPEC,
        terminate_on_tasks_completed: bool = True,
        robot_noise_ratio: float = 0.01,
        object_noise_ratio: float = 0.0005,
        render_mode: str | None = "rgb_array",
        visualization_width: int = 256,
        visualization_height: int = 256,
        fast_render: bool = True,
    ):
        super().__init__()
        self.tasks_to_complete = _check_tasks(tasks_to_complete)
        self._max_episode_steps = int(episode_length)
        self.state_spec = parse_obs_spec(state_spec)
        self.env_state_spec = parse_obs_spec(env_state_spec)
        self.terminate_on_tasks_completed = terminate_on_tasks_completed
        self.robot_noise_ratio = robot_noise_ratio
        self.object_noise_ratio = object_noise_ratio
        self.render_mode = render_mode
        self.visualization_width = visualization_width
        self.visualization_height = visualization_height
        self.fast_render = fast_render
        self.task = "franka_kitchen"
        self.task_description = kitchen_task_description(self.tasks_to_complete)

        template = kitchen_template_obs(self.tasks_to_complete)
        obs_spaces = {
            "agent_pos": spaces.Box(
                -np.inf, np.inf, (len(obs_spec_names(template, self.state_spec)),), dtype=np.float64
            )
        }
        if self.env_state_spec:
            dim = len(obs_spec_names(template, self.env_state_spec))
            obs_spaces["environment_state"] = spaces.Box(-np.inf, np.inf, (dim,), dtype=np.float64)
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Box(-1.0, 1.0, (KITCHEN_ACTION_DIM,), dtype=np.float32)
        self._env = None
        self._t = 0

    # -- construction ---------------------------------------------------------------------------------
    def _ensure_env(self) -> None:
        if self._env is not None:
            return
        if self.render_mode is not None and "MUJOCO_GL" not in os.environ and _headless():
            os.environ["MUJOCO_GL"] = "egl"
            logger.info("franka_kitchen: no display, using MUJOCO_GL=egl for offscreen rendering")
        from gymnasium_robotics.envs.franka_kitchen.kitchen_env import KitchenEnv

        kwargs: dict[str, Any] = {"robot_noise_ratio": self.robot_noise_ratio}
        if self.render_mode is not None:
            kwargs.update(
                render_mode=self.render_mode, width=self.visualization_width, height=self.visualization_height
            )
        self._env = KitchenEnv(
            tasks_to_complete=list(self.tasks_to_complete),
            terminate_on_tasks_completed=self.terminate_on_tasks_completed,
            remove_task_when_completed=True,
            object_noise_ratio=self.object_noise_ratio,
            **kwargs,
        )
        if self.fast_render:
            model = self._env.model
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0
            model.light_castshadow[:] = 0

    @property
    def kitchen(self):
        """The wrapped ``gymnasium_robotics`` ``KitchenEnv`` (built on first access)."""
        self._ensure_env()
        return self._env

    # -- observations ---------------------------------------------------------------------------------
    def format_observation(self, raw_obs: dict[str, Any]) -> dict[str, np.ndarray]:
        obs = {"agent_pos": apply_obs_spec(raw_obs, self.state_spec).astype(np.float64)}
        if self.env_state_spec:
            obs["environment_state"] = apply_obs_spec(raw_obs, self.env_state_spec).astype(np.float64)
        return obs

    def _info(self, kitchen_info: dict[str, Any]) -> dict[str, Any]:
        done = list(kitchen_info.get("episode_task_completions", []))
        n_tasks = len(self.tasks_to_complete)
        return {
            "is_success": len(done) == n_tasks,
            "n_subtasks_completed": len(done),
            "n_subtasks": n_tasks,
            "subtasks_completed": ",".join(done),
            "step_subtasks_completed": ",".join(kitchen_info.get("step_task_completions", [])),
        }

    # -- gym API --------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._ensure_env()
        super().reset(seed=seed)
        raw_obs, kitchen_info = self._env.reset(seed=seed)
        self._t = 0
        return self.format_observation(raw_obs), self._info(kitchen_info)

    def step(self, action: np.ndarray):
        self._ensure_env()
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (KITCHEN_ACTION_DIM,):
            raise ValueError(f"franka_kitchen expects an action of shape (9,), got {action.shape}")
        raw_obs, _, terminated, truncated, kitchen_info = self._env.step(np.clip(action, -1.0, 1.0))
        self._t += 1
        truncated = bool(truncated) or self._t >= self._max_episode_steps
        info = self._info(kitchen_info)
        # Reward = subtasks newly completed this step, so the episode return is the number of subtasks done.
        reward = float(len(kitchen_info.get("step_task_completions", [])))
        return self.format_observation(raw_obs), reward, bool(terminated), truncated, info

    def render(self) -> np.ndarray:
        if self.render_mode is None:
            return np.zeros((self.visualization_height, self.visualization_width, 3), dtype=np.uint8)
        self._ensure_env()
        try:
            return self._env.render()
        except Exception as exc:
            raise RuntimeError(
                f"Rendering FrankaKitchen failed ({type(exc).__name__}: {exc}). On a machine without a "
                "display set MUJOCO_GL=egl (or osmesa), or evaluate without videos with --env.render_mode=null."
            ) from exc

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


@EnvConfig.register_subclass("franka_kitchen")
@dataclass
class FrankaKitchenEnv(EnvConfig):
    """``lerobot-eval --env.type=franka_kitchen``: state-based Franka Kitchen (see module docstring)."""

    task: str | None = KITCHEN_GYM_ID
    fps: int = KITCHEN_FPS
    episode_length: int = 280
    tasks_to_complete: list[str] = field(default_factory=lambda: list(KITCHEN_COMPLETE_TASKS))
    state_spec: str = KITCHEN_STATE_SPEC
    env_state_spec: str = KITCHEN_ENV_STATE_SPEC
    terminate_on_tasks_completed: bool = True
    robot_noise_ratio: float = 0.01
    object_noise_ratio: float = 0.0005
    render_mode: str | None = "rgb_array"
    visualization_width: int = 256
    visualization_height: int = 256
    fast_render: bool = True
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(KITCHEN_ACTION_DIM,))}
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_ENV_STATE,
        }
    )

    def __post_init__(self):
        self.tasks_to_complete = _check_tasks(self.tasks_to_complete)
        template = kitchen_template_obs(self.tasks_to_complete)
        self.features["agent_pos"] = PolicyFeature(
            type=FeatureType.STATE, shape=(len(obs_spec_names(template, self.state_spec)),)
        )
        if parse_obs_spec(self.env_state_spec):
            self.features["environment_state"] = PolicyFeature(
                type=FeatureType.ENV, shape=(len(obs_spec_names(template, self.env_state_spec)),)
            )
        else:
            self.features.pop("environment_state", None)

    @property
    def gym_kwargs(self) -> dict:
        return {
            "tasks_to_complete": list(self.tasks_to_complete),
            "episode_length": self.episode_length,
            "state_spec": self.state_spec,
            "env_state_spec": self.env_state_spec,
            "terminate_on_tasks_completed": self.terminate_on_tasks_completed,
            "robot_noise_ratio": self.robot_noise_ratio,
            "object_noise_ratio": self.object_noise_ratio,
            "render_mode": self.render_mode,
            "visualization_width": self.visualization_width,
            "visualization_height": self.visualization_height,
            "fast_render": self.fast_render,
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        from lerobot.envs.utils import freeze_after_episode_end

        if n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs}")
        factory = partial(FrankaKitchenLeRobotEnv, **self.gym_kwargs)
        fns = [freeze_after_episode_end(factory) for _ in range(n_envs)]
        kwargs: dict[str, Any] = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
        if use_async_envs and n_envs > 1:
            vec = gym.vector.AsyncVectorEnv(fns, context="forkserver", **kwargs)
        else:
            vec = gym.vector.SyncVectorEnv(fns, **kwargs)
        return {self.type: {0: vec}}


# ---------------------------------------------------------------------------------------------------------
# Test fixture: a small local Minari dataset of Kitchen episodes
# ---------------------------------------------------------------------------------------------------------


def _copy_obs(obs: Any) -> Any:
    if isinstance(obs, dict):
        return {k: _copy_obs(v) for k, v in obs.items()}
    return np.array(obs, copy=True)


def _stack(steps: list[Any]) -> Any:
    if isinstance(steps[0], dict):
        return {k: _stack([s[k] for s in steps]) for k in steps[0]}
    return np.stack(steps)


def record_kitchen_minari(
    path: str | Path,
    episodes: int = 3,
    policy: str | Callable[[dict], np.ndarray] = "random",
    seed: int = 0,
    *,
    max_episode_steps: int = 50,
    dataset_id: str = "codig/kitchen/random-v0",
    tasks_to_complete: Sequence[str] = KITCHEN_COMPLETE_TASKS,
    data_format: str = "arrow",
) -> Path:
    """Record ``episodes`` FrankaKitchen-v1 episodes into a local Minari dataset; return its folder.

    TEST FIXTURE (real D4RL kitchen data cannot be downloaded here). ``path`` is a Minari datasets root
    (what ``MINARI_DATASETS_PATH`` would be); the dataset lands in ``path/<dataset_id>`` and loads with
    ``minari.load_dataset(dataset_id)`` under that root, or ``minari.MinariDataset(path/<dataset_id>/data)``.
    ``policy``: ``"random"`` (uniform in [-1, 1], seeded), ``"zero"``, or a callable ``obs -> action``.
    Episode ``i`` is reset with seed ``seed + i``.

    The episodes are written with ``minari.create_dataset_from_buffers`` rather than ``minari.DataCollector``:
    the collector's step buffer needs ``jax`` (``minari[create]``), which is not a dependency here; the data
    and metadata written are the same. ``data_format="arrow"`` because HDF5 needs ``h5py``
    (``minari[hdf5]``), also not installed.
    """
    import gymnasium_robotics
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    from lerobot_codig.data.motion_only import _minari_root

    gym.register_envs(gymnasium_robotics)
    env = gym.make(
        KITCHEN_GYM_ID,
        tasks_to_complete=list(tasks_to_complete),
        max_episode_steps=max_episode_steps,
        disable_env_checker=True,
    )
    rng = np.random.default_rng(seed)
    act_space = env.action_space
    if policy == "random":
        name = "random"

        def act(_obs):
            return rng.uniform(act_space.low, act_space.high).astype(act_space.dtype)
    elif policy == "zero":
        name = "zero"

        def act(_obs):
            return np.zeros(act_space.shape, dtype=act_space.dtype)
    elif callable(policy):
        name = getattr(policy, "__name__", "scripted")
        act = policy
    else:
        raise ValueError(f"policy must be 'random', 'zero' or a callable, got {policy!r}")

    buffers = []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            observations, actions, rewards, terms, truncs = [_copy_obs(obs)], [], [], [], []
            while True:
                action = np.asarray(act(obs), dtype=act_space.dtype)
                obs, reward, terminated, truncated, _ = env.step(action)
                observations.append(_copy_obs(obs))
                actions.append(action)
                rewards.append(float(reward))
                terms.append(bool(terminated))
                truncs.append(bool(truncated))
                if terminated or truncated:
                    break
            buffers.append(
                EpisodeBuffer(
                    id=i,
                    seed=seed + i,
                    observations=_stack(observations),
                    actions=np.stack(actions),
                    rewards=rewards,
                    terminations=terms,
                    truncations=truncs,
                )
            )
        root = Path(path).absolute()
        root.mkdir(parents=True, exist_ok=True)
        with _minari_root(root), warnings.catch_warnings():
            # minari nags about unset author / code_permalink / eval_env metadata: not useful for a fixture.
            warnings.filterwarnings("ignore", category=UserWarning, module=r"minari\.")
            minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=buffers,
                env=env,
                algorithm_name=f"{name} policy (lerobot_codig test fixture)",
                description=(
                    f"{episodes} FrankaKitchen-v1 episodes of at most {max_episode_steps} steps with a {name} "
                    "policy, recorded by lerobot_codig.envs.kitchen.record_kitchen_minari as a test fixture."
                ),
                data_format=data_format,
            )
    finally:
        env.close()
    return root / dataset_id
