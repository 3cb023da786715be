"""Composable Diffusion Guidance (CoDiG) for LeRobot: the core the policy types are built on.

This package holds the CoDiG maths (:mod:`lerobot_codig.composition`, pure torch), the networks,
the data tools, the env types and the benchmark runner. The LeRobot policy types live in the
top-level ``policies/`` folder, imported as ``lerobot_policy_codig`` (the name LeRobot's plugin
discovery looks for). They are built on this package; of this package, only the benchmark
runner's ``study`` diagnostic loads them, lazily, to read its checkpoints.

Importing this package registers the env types of :mod:`lerobot_codig.envs` with LeRobot's
``EnvConfig`` registry.
"""

from lerobot_codig import envs  # noqa: F401

__version__ = "0.1.0"
