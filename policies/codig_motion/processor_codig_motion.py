"""Pre/post processors of ``codig_motion``: LeRobot's default pipeline (rename, batch, device,
normalize; unnormalize, cpu) over the state and action features."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from lerobot_policy_codig.codig_motion.configuration_codig_motion import CoDiGMotionConfig


def make_codig_motion_pre_post_processors(
    config: CoDiGMotionConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    return make_default_pre_post_processors(config, dataset_stats)
