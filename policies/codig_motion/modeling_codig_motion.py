"""``codig_motion`` policy: eps_theta(x_t, y^r, t) trained with Eq. 15."""

from __future__ import annotations

from typing import Any

from lerobot_codig.networks.denoiser import ConditionalDenoiser
from lerobot_policy_codig.codig_motion.configuration_codig_motion import CoDiGMotionConfig
from lerobot_policy_codig.common.modeling_common import CoDiGPolicyBase, build_denoiser


class CoDiGMotionPolicy(CoDiGPolicyBase):
    """The motion model: a DiT over the action chunk conditioned on proprioception only."""

    config_class = CoDiGMotionConfig
    name = "codig_motion"

    def _build_model(self, **kwargs: Any) -> ConditionalDenoiser:
        return build_denoiser(self.config)  # trained with the base class's loss, Eq. 15
