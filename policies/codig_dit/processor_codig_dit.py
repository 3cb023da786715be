"""Pre/post processors of ``codig_dit``: LeRobot's default pipeline over all its features.

With ``init_from`` (DiT x2 Pt.), state and action are normalized with the motion model's
statistics, the space its weights were trained in; other inputs with the visual dataset's.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_policy_codig.codig_dit.configuration_codig_dit import CoDiGDiTConfig
from lerobot_policy_codig.common.checkpoints import load_checkpoint_statistics, resolve_checkpoint


def make_codig_dit_pre_post_processors(
    config: CoDiGDiTConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    statistics = dict(dataset_stats or {})
    if config.init_from:
        checkpoint = resolve_checkpoint(config.init_from, config.init_from_revision, field_name="init_from")
        motion_statistics = load_checkpoint_statistics(checkpoint, field_name="init_from")
        statistics.update(
            {key: motion_statistics[key] for key in (OBS_STATE, ACTION) if key in motion_statistics}
        )
    return make_default_pre_post_processors(config, statistics)
