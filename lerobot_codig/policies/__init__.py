"""LeRobot policy types, one sub-package each (``configuration_*``, ``modeling_*``, ``processor_*``).

Importing the configuration modules registers ``codig_motion``, ``codig_guidance`` and
``codig_dit`` with LeRobot's ``PreTrainedConfig`` registry; LeRobot imports the matching
``modeling_*`` and ``processor_*`` modules by its naming convention when it needs them.
"""

from lerobot_codig.policies.codig_dit import CoDiGDiTConfig
from lerobot_codig.policies.codig_guidance import CoDiGConfig
from lerobot_codig.policies.codig_motion import CoDiGMotionConfig
from lerobot_codig.policies.common.checkpoints import install_offline_hint

# `--policy.path=org/name` missing from an offline cache: say so, and how to fix it (see the docstring).
install_offline_hint()

__all__ = ["CoDiGConfig", "CoDiGDiTConfig", "CoDiGMotionConfig"]
