"""``codig_guidance`` policy (``CoDiGPolicy``): a frozen prior eps_theta plus a guidance model
eps_phi trained on the residual of Eq. 16, sampled with eps = eps_theta + w * eps_phi (Eq. 14)."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.configs import FeatureType, PreTrainedConfig
from torch import Tensor, nn

from lerobot_codig.composition import ComposedDenoiser, residual_guidance_loss
from lerobot_policy_codig.codig_guidance.configuration_codig_guidance import CoDiGConfig
from lerobot_policy_codig.common.checkpoints import (
    decode_config,
    encode_config,
    load_checkpoint_config,
    load_checkpoint_weights,
    resolve_checkpoint,
    strip_prefix,
)
from lerobot_policy_codig.common.configuration_common import DIFFUSION_PROCESS_FIELDS, CoDiGBaseConfig
from lerobot_policy_codig.common.modeling_common import CoDiGPolicyBase, build_denoiser

PRIOR_TYPES = ("codig_motion", "codig_guidance")


def build_noise_model(config: CoDiGBaseConfig) -> nn.Module:
    """The noise model a config describes; a ``codig_guidance`` config nests its prior (Eq. 9)."""
    if not isinstance(config, CoDiGConfig):
        return build_denoiser(config)
    if config.prior_config is None:
        raise ValueError(
            "codig_guidance config has no prior_config: this checkpoint was not written by a trained "
            "codig_guidance policy. Train one with --policy.motion_prior_path=<prior checkpoint>."
        )
    prior = build_noise_model(decode_config(config.prior_config))
    return ComposedDenoiser(prior, build_denoiser(config), config.guidance_scale)


def check_prior_compatible(config: CoDiGConfig, prior: PreTrainedConfig, source: str) -> None:
    """Fail before training when the prior and the guidance model would not compose."""
    where = f"motion_prior_path={source!r}"
    if prior.type not in PRIOR_TYPES:
        raise ValueError(
            f"{where} is a '{prior.type}' checkpoint; a CoDiG prior must be one of {list(PRIOR_TYPES)}. "
            "Train it with `lerobot-train --policy.type=codig_motion` on motion-only data."
        )
    mismatches = []
    prior_action, action = prior.action_feature, config.action_feature
    if prior_action.shape != action.shape:
        mismatches.append(
            f"action dimension: prior {tuple(prior_action.shape)} vs dataset {tuple(action.shape)} "
            "(train the prior on the same robot's action space)"
        )
    prior_state, state = prior.robot_state_feature, config.robot_state_feature
    if prior_state is not None and prior_state.shape != state.shape:
        mismatches.append(
            f"observation.state dimension: prior {tuple(prior_state.shape)} vs dataset {tuple(state.shape)}"
        )
    for field_name in ("horizon", "n_obs_steps", *DIFFUSION_PROCESS_FIELDS):
        prior_value, value = getattr(prior, field_name), getattr(config, field_name)
        if prior_value != value:
            mismatches.append(
                f"{field_name}: prior {prior_value!r} vs guidance {value!r} (set --policy.{field_name}={prior_value!r})"
            )
    for key, feature in prior.input_features.items():
        if key not in config.input_features:
            mismatches.append(
                f"input '{key}': the prior needs it but the dataset has {sorted(config.input_features)}"
            )
        elif feature.type is not FeatureType.VISUAL and feature.shape != config.input_features[key].shape:
            mismatches.append(
                f"input '{key}' shape: prior {tuple(feature.shape)} vs dataset {tuple(config.input_features[key].shape)}"
            )
    if mismatches:
        raise ValueError(f"{where} does not match this guidance model:\n  - " + "\n  - ".join(mismatches))


class CoDiGPolicy(CoDiGPolicyBase):
    """Composable Diffusion Guidance: a motion prior plus a vision guidance model.

    ``self.model`` is a :class:`ComposedDenoiser` with ``prior`` (frozen: no gradients, not in the
    optimizer, always in eval mode) and ``guidance`` (trained with Eq. 16). The prior's weights are
    part of this policy's state dict and its config is embedded in ``config.prior_config``, so a
    saved checkpoint loads without the prior's original folder.
    """

    config_class = CoDiGConfig
    name = "codig_guidance"
    config: CoDiGConfig

    def _build_model(self, loading_checkpoint: bool = False, **kwargs: Any) -> ComposedDenoiser:
        prior_weights = None
        if not loading_checkpoint:
            prior_weights = self._read_prior()
        prior_config = decode_config(self.config.prior_config)
        check_prior_compatible(self.config, prior_config, str(self.config.motion_prior_path))
        prior = build_noise_model(prior_config)
        if prior_weights is not None:
            missing, unexpected = prior.load_state_dict(strip_prefix(prior_weights, "model."), strict=False)
            if missing or unexpected:
                raise ValueError(
                    f"motion_prior_path={self.config.motion_prior_path!r}: its weights do not fit its own "
                    f"config (missing {missing[:5]}, unexpected {unexpected[:5]}); the checkpoint is inconsistent."
                )
        prior.requires_grad_(False)
        prior.eval()
        return ComposedDenoiser(prior, build_denoiser(self.config), self.config.guidance_scale)

    def _read_prior(self) -> dict[str, Tensor]:
        """Resolve ``motion_prior_path``, embed its config, and return its weights."""
        if not self.config.motion_prior_path:
            raise ValueError(
                "codig_guidance needs a prior: set --policy.motion_prior_path to a codig_motion checkpoint "
                "folder (outputs/train/<run>/checkpoints/last/pretrained_model) or a Hub repo id."
            )
        checkpoint = resolve_checkpoint(
            self.config.motion_prior_path, self.config.motion_prior_revision, field_name="motion_prior_path"
        )
        prior_config = load_checkpoint_config(checkpoint, field_name="motion_prior_path")
        check_prior_compatible(self.config, prior_config, checkpoint.source)
        self.config.prior_config = encode_config(prior_config)
        self.config.motion_prior_commit = checkpoint.commit
        return load_checkpoint_weights(checkpoint, field_name="motion_prior_path")

    def train(self, mode: bool = True) -> CoDiGPolicy:
        super().train(mode)
        # LeRobot calls policy.train() after every evaluation; the frozen prior stays in eval mode.
        self.model.prior.eval()
        return self

    def compute_loss(
        self,
        observations: dict[str, Tensor],
        actions: Tensor,
        action_is_pad: Tensor | None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        return residual_guidance_loss(
            self.model.prior,
            self.model.guidance,
            self.noise_scheduler,
            actions,
            observations,
            observation_noise_std=self.config.observation_noise_std,
            action_is_pad=action_is_pad,
            generator=generator,
        )
