"""Env types registered with LeRobot's ``EnvConfig`` registry (``lerobot-eval --env.type=...``)."""

from lerobot_codig.envs import (
    kitchen,  # noqa: F401
    metaworld_fast,  # noqa: F401
)
