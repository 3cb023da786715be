"""``codig_guidance``: the CoDiG policy, a frozen prior plus a vision guidance model."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lerobot.configs import PreTrainedConfig

from lerobot_policy_codig.common.configuration_common import CoDiGBaseConfig


@PreTrainedConfig.register_subclass("codig_guidance")
@dataclass
class CoDiGConfig(CoDiGBaseConfig):
    """CoDiG (Sec. 3.2): eps = eps_theta(x_t, y^r, t) + w * eps_phi(x_t, y^c, y^r, t).

    Args:
        motion_prior_path: the prior eps_theta: a local checkpoint folder (``.../pretrained_model``)
            or a Hub repo id, of a ``codig_motion`` policy or, to stack a further modality (Eq. 9),
            of another ``codig_guidance`` policy. Read once, at the start of training.
        motion_prior_revision: Hub revision (branch, tag or commit) of ``motion_prior_path``.
        guidance_scale: w of Eq. 14. The paper's composition (Bayes' rule) is w = 1; other values
            are for study only.
        observation_noise_std: tau, the std of the Gaussian kernel N(y~; y, tau^2 I) applied to the
            (normalized) observations while training the guidance model (Eq. 16). 0 disables it.
        prior_config: filled in automatically: the prior's full config, so that the checkpoint is
            self-contained (the prior's weights are in model.safetensors under ``model.prior.``).
        motion_prior_commit: filled in automatically: the Hub commit the prior was resolved to.
    """

    motion_prior_path: str | None = None
    motion_prior_revision: str | None = None
    guidance_scale: float = 1.0
    observation_noise_std: float = 0.0
    prior_config: dict[str, Any] | None = None
    motion_prior_commit: str | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.observation_noise_std < 0:
            raise ValueError(f"observation_noise_std (tau) must be >= 0, got {self.observation_noise_std}.")

    def validate_features(self) -> None:
        self._require_state_and_action()
