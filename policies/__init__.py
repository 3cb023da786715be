"""``lerobot_policy_codig``: the CoDiG policy types, as LeRobot's plugin discovery imports them.

The source lives in the repository's top-level ``policies/`` folder (``pyproject.toml`` maps it to
this import name). LeRobot imports every installed distribution whose name starts with
``lerobot_policy_``, so importing this package is what registers, with LeRobot's draccus registries:
- the policy types ``codig_motion``, ``codig_guidance`` (``CoDiGPolicy``) and ``codig_dit``, one
  sub-package each with LeRobot's ``configuration_*``, ``modeling_*`` and ``processor_*`` modules.
  Importing the configuration modules registers the types; LeRobot imports the matching
  ``modeling_*`` and ``processor_*`` modules by its naming convention when it needs them;
- the env types of :mod:`lerobot_codig.envs` (``metaworld_fast``, ``franka_kitchen``), by importing
  :mod:`lerobot_codig`, the core (maths, networks, data tools, env types) these types build on.
"""

import lerobot_codig  # noqa: F401  (registers the env types)
from lerobot_policy_codig.codig_dit import CoDiGDiTConfig
from lerobot_policy_codig.codig_guidance import CoDiGConfig
from lerobot_policy_codig.codig_motion import CoDiGMotionConfig
from lerobot_policy_codig.common.checkpoints import install_offline_hint

# `--policy.path=org/name` missing from an offline cache: say so, and how to fix it (see the docstring).
install_offline_hint()

__all__ = ["CoDiGConfig", "CoDiGDiTConfig", "CoDiGMotionConfig"]
