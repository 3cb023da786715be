"""``metaworld_fast``: LeRobot's MetaWorld env with a configurable image size and render quality.

``lerobot-eval --env.type=metaworld_fast --env.task=box-close-v3 ...`` works once the plugin is
installed (LeRobot's ``register_third_party_plugins()`` imports ``lerobot_codig``, which imports this
module).

Semantics are LeRobot's built-in ``--env.type=metaworld`` (``lerobot.envs.metaworld.MetaworldEnv``),
which this module subclasses rather than copies: camera ``corner2`` (with LeRobot's camera-position
fix), image flipped on both axes, ``agent_pos = raw_obs[:4]`` (hand xyz, gripper opening), action
``Box(-1, 1, (4,))``, success = ``info["success"]`` (the episode terminates on success),
``reset(seed=s)`` fixes the object poses, the same ``features_map`` (``agent_pos`` ->
``observation.state``, ``pixels/top`` -> ``observation.image``), the same task descriptions and fps 80.

What differs, and only when asked for:

- ``image_size`` (default 96): the camera renders ``image_size x image_size`` instead of LeRobot's fixed
  480x480, and ``features`` reports that shape so ``env_to_policy_features`` gives the right shapes.
- ``render_quality``: ``"fast"`` (default) turns shadows (``light_castshadow``), multisampling
  (``vis.quality.offsamples``) and reflections (``mat_reflectance``) off in the MuJoCo model. These are
  visual-only model fields: physics, observations and success are unchanged. ``"default"`` keeps the
  model's defaults; with ``image_size=480`` it gives the stock env's images pixel for pixel.
- ``obs_type="agent_pos"``: state only, and the env never renders (no GL context is even created). Used
  to collect motion-only data. LeRobot's ``"pixels"`` and ``"pixels_agent_pos"`` are kept.
- ``episode_length`` is honoured: ``_max_episode_steps`` (what ``lerobot-eval`` caps a rollout at) equals
  it and ``step`` returns ``truncated=True`` when it is reached. The stock env ignores its config's
  ``episode_length`` (400) and always uses 500, which is therefore this env's default.
- ``render()`` returns the frame already rendered for the current observation instead of rendering the
  same state twice (``lerobot-eval`` calls it every step to write videos); the image is identical.
- Each render first makes the env's own GL context current, so several envs in one process (a
  ``SyncVectorEnv`` with ``--eval.batch_size > 1``) each get their own picture; with the stock env all but
  the most recently created env read a blank frame there.
"""

from __future__ import annotations

import difflib
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dataclasses import dataclass  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402
from lerobot.configs import FeatureType, PolicyFeature  # noqa: E402
from lerobot.envs.configs import EnvConfig, _make_vec_env_cls  # noqa: E402
from lerobot.envs.configs import MetaworldEnv as _StockMetaworldConfig  # noqa: E402
from lerobot.envs.metaworld import (  # noqa: E402
    DIFFICULTY_TO_TASKS,
    OBS_DIM,
    TASK_DESCRIPTIONS,
    TASK_POLICY_MAPPING,
)
from lerobot.envs.metaworld import MetaworldEnv as _StockMetaworldEnv  # noqa: E402
from lerobot.envs.utils import _LazyAsyncVectorEnv  # noqa: E402

ENV_TYPE = "metaworld_fast"
RENDER_QUALITIES = ("fast", "default")
OBS_TYPES = ("pixels_agent_pos", "pixels", "agent_pos")
DEFAULT_IMAGE_SIZE = 96
# MetaWorld's max_path_length; what LeRobot's stock env really uses as `_max_episode_steps`.
DEFAULT_EPISODE_LENGTH = 500
METAWORLD_FPS = _StockMetaworldConfig.fps  # 80

__all__ = [
    "ENV_TYPE",
    "METAWORLD_FPS",
    "MetaworldFastConfig",
    "MetaworldFastEnv",
    "RENDER_QUALITIES",
    "apply_render_quality",
    "create_metaworld_fast_envs",
    "expert_policy_for",
    "resolve_tasks",
    "validate_task_name",
]


# ---- validation helpers ------------------------------------------------------------------------


def validate_task_name(task: str, field_name: str = "task") -> str:
    """Return the MetaWorld task name (``metaworld-`` prefix stripped); raise on unknown names.

    The error names the field, the value, the close matches and the fix.
    """
    if not isinstance(task, str) or not task.strip():
        raise ValueError(f"{field_name}={task!r} is not a MetaWorld task name. Fix: pass e.g. box-close-v3.")
    name = task.strip().replace("metaworld-", "")
    if name in TASK_DESCRIPTIONS:
        return name
    matches = difflib.get_close_matches(name, list(TASK_DESCRIPTIONS), n=5, cutoff=0.5)
    hint = f" Close matches: {', '.join(matches)}." if matches else ""
    raise ValueError(
        f"{field_name}={task!r} is not a MetaWorld task.{hint} "
        f"Fix: pass one of the {len(TASK_DESCRIPTIONS)} MetaWorld v3 task names (e.g. box-close-v3)."
    )


def resolve_tasks(task: str, field_name: str = "task") -> dict[str, list[str]]:
    """Expand ``task`` like LeRobot does: comma-separated task names or difficulty groups.

    Returns ``{group: [task names]}``; a plain task name is its own group.
    """
    groups = [t.strip() for t in str(task).split(",") if t.strip()]
    if not groups:
        raise ValueError(f"{field_name}={task!r} is empty. Fix: pass a MetaWorld task, e.g. box-close-v3.")
    out: dict[str, list[str]] = {}
    for group in groups:
        if group in DIFFICULTY_TO_TASKS:
            out[group] = list(DIFFICULTY_TO_TASKS[group])
        else:
            validate_task_name(group, field_name)
            out[group] = [group]
    return out


def _validate_env_args(image_size: Any, render_quality: Any, obs_type: Any, episode_length: Any) -> None:
    if isinstance(image_size, bool) or not isinstance(image_size, int) or image_size <= 0:
        raise ValueError(
            f"image_size={image_size!r} is invalid: it must be a positive integer (pixels per side). "
            f"Fix: pass e.g. image_size={DEFAULT_IMAGE_SIZE}."
        )
    if render_quality not in RENDER_QUALITIES:
        raise ValueError(
            f"render_quality={render_quality!r} is invalid. Fix: use one of {list(RENDER_QUALITIES)}."
        )
    if obs_type not in OBS_TYPES:
        raise ValueError(f"obs_type={obs_type!r} is invalid. Fix: use one of {list(OBS_TYPES)}.")
    if isinstance(episode_length, bool) or not isinstance(episode_length, int) or episode_length <= 0:
        raise ValueError(
            f"episode_length={episode_length!r} is invalid: it must be a positive integer (env steps). "
            f"Fix: pass e.g. episode_length={DEFAULT_EPISODE_LENGTH}."
        )


def apply_render_quality(mj_env: Any, image_size: int, render_quality: str) -> None:
    """Configure a MetaWorld (gymnasium ``MujocoEnv``) env's offscreen rendering before its first render.

    Sets the render size and, for ``"fast"``, turns off shadows, multisampling and reflections. Only
    visual model fields are touched. Must run before the renderer's GL context exists (it is lazy).
    """
    renderer = mj_env.mujoco_renderer
    if getattr(renderer, "_viewers", None):
        raise RuntimeError("apply_render_quality must be called before the env first renders.")
    model = mj_env.model
    mj_env.width = mj_env.height = image_size
    renderer.width = renderer.height = image_size
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), image_size)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), image_size)
    if render_quality == "fast":
        model.vis.quality.offsamples = 0  # no multisampling (read when the MjrContext is made)
        model.light_castshadow[:] = 0  # no shadow-map passes
        model.mat_reflectance[:] = 0.0  # no reflection passes
    # "default": keep the model's own settings.


# ---- the gym env -------------------------------------------------------------------------------


class MetaworldFastEnv(_StockMetaworldEnv):
    """LeRobot's ``MetaworldEnv`` with ``image_size``, ``render_quality``, ``episode_length`` and a
    no-render ``obs_type="agent_pos"``.

    ``last_raw_obs`` holds the full 39-d MetaWorld observation behind the current observation (what
    MetaWorld's scripted expert policies need).
    """

    def __init__(
        self,
        task: str,
        obs_type: str = "pixels_agent_pos",
        render_mode: str = "rgb_array",
        image_size: int = DEFAULT_IMAGE_SIZE,
        render_quality: str = "fast",
        episode_length: int = DEFAULT_EPISODE_LENGTH,
        camera_name: str = "corner2",
    ):
        _validate_env_args(image_size, render_quality, obs_type, episode_length)
        task = validate_task_name(task)
        super().__init__(
            task=task,
            camera_name=camera_name,
            obs_type="pixels_agent_pos" if obs_type == "agent_pos" else obs_type,
            render_mode=render_mode,
            observation_width=image_size,
            observation_height=image_size,
            visualization_width=image_size,
            visualization_height=image_size,
        )
        self.obs_type = obs_type
        if obs_type == "agent_pos":
            self.observation_space = spaces.Dict(
                {"agent_pos": spaces.Box(low=-1000.0, high=1000.0, shape=(OBS_DIM,), dtype=np.float64)}
            )
        self.image_size = image_size
        self.render_quality = render_quality
        self.episode_length = episode_length
        self._max_episode_steps = episode_length
        self._elapsed_steps = 0
        self._frame: np.ndarray | None = None  # image of the current observation, for render()
        self.last_raw_obs: np.ndarray | None = None

    def _ensure_env(self) -> None:
        if self._env is not None:
            return
        super()._ensure_env()
        apply_render_quality(self._env, self.image_size, self.render_quality)
        # MetaWorld refuses steps past max_path_length (500); let a longer episode_length run.
        self._env.max_path_length = max(int(self._env.max_path_length), self.episode_length)

    def _format_raw_obs(self, raw_obs: np.ndarray):
        self.last_raw_obs = np.array(raw_obs, dtype=np.float64, copy=True)
        if self.obs_type == "agent_pos":
            return {"agent_pos": raw_obs[:4]}  # no rendering at all
        self._make_context_current()
        obs = super()._format_raw_obs(raw_obs)
        self._frame = obs["pixels"]
        return obs

    def _make_context_current(self) -> None:
        """Make this env's GL context current before rendering.

        gymnasium's offscreen viewer renders into whatever context is current, which is the one made
        last: with several envs in one process (``SyncVectorEnv``, ``--eval.batch_size > 1``) every env
        but the newest would read a blank or foreign frame. One cheap ``eglMakeCurrent`` per frame.
        """
        viewers = getattr(getattr(self._env, "mujoco_renderer", None), "_viewers", None)
        viewer = viewers.get("rgb_array") if viewers else None
        if viewer is not None:
            viewer.make_context_current()

    def render(self) -> np.ndarray:
        if self._frame is not None:
            return self._frame.copy()
        self._make_context_current()
        return super().render()

    def reset(self, seed: int | None = None, **kwargs):
        self._frame = None
        self._elapsed_steps = 0
        return super().reset(seed=seed, **kwargs)

    def step(self, action: np.ndarray):
        self._frame = None
        observation, reward, terminated, truncated, info = super().step(action)
        if not terminated:  # on termination the stock env has already reset itself (and our counter)
            self._elapsed_steps += 1
            if self._elapsed_steps >= self._max_episode_steps:
                truncated = True
        return observation, reward, terminated, truncated, info


def create_metaworld_fast_envs(
    task: str,
    n_envs: int,
    gym_kwargs: dict[str, Any] | None = None,
    env_cls: Any = None,
) -> dict[str, dict[int, Any]]:
    """``lerobot.envs.metaworld.create_metaworld_envs`` for :class:`MetaworldFastEnv`.

    Same return shape ``{group: {task_id: vec_env}}``, same task/difficulty-group expansion, same lazy
    async vector env.
    """
    if env_cls is None or not callable(env_cls):
        raise ValueError("env_cls must be a callable that wraps a list of environment factory callables.")
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs <= 0:
        raise ValueError(f"n_envs must be a positive int; got {n_envs}.")
    gym_kwargs = dict(gym_kwargs or {})
    is_async = env_cls is gym.vector.AsyncVectorEnv
    cached = (None, None, None)
    out: dict[str, dict[int, Any]] = {}
    for group, tasks in resolve_tasks(task).items():
        out[group] = {}
        for tid, task_name in enumerate(tasks):
            fns = [(lambda tn=task_name: MetaworldFastEnv(task=tn, **gym_kwargs)) for _ in range(n_envs)]
            if is_async:
                lazy = _LazyAsyncVectorEnv(fns, *cached)
                if cached[0] is None:
                    cached = (lazy.observation_space, lazy.action_space, lazy.metadata)
                out[group][tid] = lazy
            else:
                out[group][tid] = env_cls(fns)
    return out


# ---- the LeRobot env config --------------------------------------------------------------------


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class MetaworldFastConfig(_StockMetaworldConfig):
    """``--env.type=metaworld_fast``: LeRobot's ``metaworld`` config plus ``image_size`` and ``render_quality``.

    Fields: ``task`` (a MetaWorld task, a comma-separated list, or a difficulty group), ``fps`` (80),
    ``episode_length`` (500, honoured), ``obs_type`` (``pixels_agent_pos`` | ``pixels`` | ``agent_pos``),
    ``render_mode``, ``multitask_eval``, ``image_size`` (96), ``render_quality`` (``fast`` | ``default``),
    plus ``features``/``features_map`` as in LeRobot's config (image shape = ``image_size``).
    """

    task: str = "box-close-v3"
    episode_length: int = DEFAULT_EPISODE_LENGTH
    image_size: int = DEFAULT_IMAGE_SIZE
    render_quality: str = "fast"

    def __post_init__(self):
        _validate_env_args(self.image_size, self.render_quality, self.obs_type, self.episode_length)
        if self.task is None:
            raise ValueError("task=None: MetaWorld requires a task. Fix: pass --env.task=box-close-v3.")
        resolve_tasks(self.task, field_name="task")
        image_shape = (self.image_size, self.image_size, 3)
        # Rebuild the obs entries so a config reloaded with another image_size stays consistent.
        for key in ("top", "agent_pos", "pixels/top"):
            self.features.pop(key, None)
        if self.obs_type == "pixels":
            self.features["top"] = PolicyFeature(type=FeatureType.VISUAL, shape=image_shape)
        elif self.obs_type == "pixels_agent_pos":
            self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(OBS_DIM,))
            self.features["pixels/top"] = PolicyFeature(type=FeatureType.VISUAL, shape=image_shape)
        else:  # agent_pos
            self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(OBS_DIM,))

    @property
    def gym_kwargs(self) -> dict:
        return {
            "obs_type": self.obs_type,
            "render_mode": self.render_mode,
            "image_size": self.image_size,
            "render_quality": self.render_quality,
            "episode_length": self.episode_length,
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        env_cls = _make_vec_env_cls(use_async_envs, n_envs)
        return create_metaworld_fast_envs(
            task=self.task, n_envs=n_envs, gym_kwargs=self.gym_kwargs, env_cls=env_cls
        )


def expert_policy_for(task: str):
    """MetaWorld's scripted expert for ``task`` (an object with ``get_action(raw_obs_39d)``)."""
    return TASK_POLICY_MAPPING[validate_task_name(task)]()
