"""Composable Diffusion Guidance (CoDiG) for LeRobot.

Importing this package registers, with LeRobot's draccus registries:
- policy types ``codig_motion``, ``codig_guidance`` (``CoDiGPolicy``) and ``codig_dit``;
- the env types in :mod:`lerobot_codig.envs`.
"""

from lerobot_codig import envs, policies  # noqa: F401

__version__ = "0.1.0"
