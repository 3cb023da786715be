"""``codig_dit`` policy: the conditional diffusion baseline eps(x_t, y, t), trained with Eq. 7."""

from __future__ import annotations

from typing import Any

import torch

from lerobot_codig.networks.denoiser import ConditionalDenoiser
from lerobot_policy_codig.codig_dit.configuration_codig_dit import CoDiGDiTConfig
from lerobot_policy_codig.common.checkpoints import (
    load_checkpoint_config,
    load_checkpoint_weights,
    resolve_checkpoint,
    strip_prefix,
)
from lerobot_policy_codig.common.configuration_common import DIFFUSION_PROCESS_FIELDS
from lerobot_policy_codig.common.modeling_common import CoDiGPolicyBase, build_denoiser

# The first layer that reads the observation encoding; its input columns are ordered as the
# ObservationEncoder concatenates them: state first, then environment state, then cameras.
OBSERVATION_INPUT_WEIGHT = "dit.observation_projection.0.weight"


class CoDiGDiTPolicy(CoDiGPolicyBase):
    """One DiT conditioned on proprioception, environment state and cameras together, trained with
    the base class's plain denoising loss (Eq. 7)."""

    config_class = CoDiGDiTConfig
    name = "codig_dit"
    config: CoDiGDiTConfig

    def _build_model(self, loading_checkpoint: bool = False, **kwargs: Any) -> ConditionalDenoiser:
        model = build_denoiser(self.config)
        if self.config.init_from and not loading_checkpoint:
            self._initialize_from_motion_model(model)
        return model

    def _initialize_from_motion_model(self, model: ConditionalDenoiser) -> None:
        """DiT x2 Pt.: start from a motion model, with the extra inputs' columns at zero."""
        checkpoint = resolve_checkpoint(
            self.config.init_from, self.config.init_from_revision, field_name="init_from"
        )
        motion_config = load_checkpoint_config(checkpoint, field_name="init_from")
        where = f"init_from={checkpoint.source!r}"
        if motion_config.type != "codig_motion":
            raise ValueError(
                f"{where} is a '{motion_config.type}' checkpoint; init_from needs a codig_motion one."
            )
        for field_name in ("horizon", "n_obs_steps", *DIFFUSION_PROCESS_FIELDS):
            if getattr(motion_config, field_name) != getattr(self.config, field_name):
                raise ValueError(
                    f"{where}: {field_name} is {getattr(motion_config, field_name)!r} in the motion model but "
                    f"{getattr(self.config, field_name)!r} here; set --policy.{field_name} to match."
                )
        motion_weights = strip_prefix(load_checkpoint_weights(checkpoint, field_name="init_from"), "model.")
        own_weights = model.state_dict()
        for name, value in motion_weights.items():
            if name not in own_weights:
                raise ValueError(
                    f"{where}: weight '{name}' has no counterpart in this DiT (different architecture?)."
                )
            target = own_weights[name]
            if name == OBSERVATION_INPUT_WEIGHT:
                if value.shape[0] != target.shape[0] or value.shape[1] > target.shape[1]:
                    raise ValueError(
                        f"{where}: '{name}' has shape {tuple(value.shape)}, this DiT {tuple(target.shape)}."
                    )
                widened = torch.zeros_like(target)
                widened[:, : value.shape[1]] = value
                value = widened
            elif value.shape != target.shape:
                raise ValueError(
                    f"{where}: '{name}' has shape {tuple(value.shape)} there but {tuple(target.shape)} here; "
                    "use the same dit_preset (and dit_* sizes) as the motion model."
                )
            own_weights[name] = value
        model.load_state_dict(own_weights)
