"""Pre/post processors of ``codig_guidance``.

Both networks must see one normalized action space (Eq. 14 adds their predictions), and the
prior must see its inputs as it was trained on them. So actions and every input of the prior
(``observation.state`` for a motion prior) are normalized with the *prior's* statistics, read from
the prior checkpoint's preprocessor; guidance-only inputs (cameras) with the visual dataset's.
The merged statistics are saved with the CoDiG checkpoint, which needs no prior folder afterwards.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from lerobot_policy_codig.codig_guidance.configuration_codig_guidance import CoDiGConfig
from lerobot_policy_codig.common.checkpoints import (
    decode_config,
    load_checkpoint_statistics,
    resolve_checkpoint,
)


def load_prior_statistics(config: CoDiGConfig) -> dict[str, dict[str, torch.Tensor]]:
    """The prior's normalization statistics for the prior's own inputs and the action."""
    checkpoint = resolve_checkpoint(
        config.motion_prior_path, config.motion_prior_revision, field_name="motion_prior_path"
    )
    statistics = load_checkpoint_statistics(checkpoint, field_name="motion_prior_path")
    if config.prior_config is None:  # the processors are being built before the policy
        return statistics
    prior = decode_config(config.prior_config)
    prior_keys = {*prior.input_features, *prior.output_features}
    return {key: value for key, value in statistics.items() if key in prior_keys}


def make_codig_guidance_pre_post_processors(
    config: CoDiGConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    statistics = dict(dataset_stats or {})
    if config.motion_prior_path:
        statistics.update(load_prior_statistics(config))
    return make_default_pre_post_processors(config, statistics)
