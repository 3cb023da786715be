"""Env types registered with LeRobot's ``EnvConfig`` registry (``lerobot-eval --env.type=...``)."""

from lerobot_codig.envs import metaworld_fast  # noqa: F401
from lerobot_codig.envs import kitchen  # noqa: F401
