"""``codig_motion``: the motion model eps_theta(x_t, y^r, t), trained on proprioception-action data."""

from __future__ import annotations

import logging
from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.utils.constants import OBS_STATE

from lerobot_policy_codig.common.configuration_common import CoDiGBaseConfig


@PreTrainedConfig.register_subclass("codig_motion")
@dataclass
class CoDiGMotionConfig(CoDiGBaseConfig):
    """The motion prior pi_mm of the paper (Eq. 15).

    It conditions on ``observation.state`` only: any other input feature of the dataset (cameras,
    environment state) is dropped from ``input_features``, so the same visual dataset can also
    serve as motion data.
    """

    def validate_features(self) -> None:
        self._require_state_and_action()
        ignored = sorted(key for key in self.input_features if key != OBS_STATE)
        if ignored:
            logging.info("codig_motion conditions on %s only; ignoring inputs %s", OBS_STATE, ignored)
            self.input_features = {OBS_STATE: self.input_features[OBS_STATE]}
