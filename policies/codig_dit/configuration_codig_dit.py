"""``codig_dit``: the paper's baseline, one DiT conditioned on all observations (Eq. 7)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from lerobot_policy_codig.common.configuration_common import CoDiGBaseConfig


@PreTrainedConfig.register_subclass("codig_dit")
@dataclass
class CoDiGDiTConfig(CoDiGBaseConfig):
    """The conditional DiT baseline: the same network as CoDiG's, conditioned on every input.

    Args:
        init_from: a ``codig_motion`` checkpoint (folder or Hub repo id) to initialise from: the
            paper's "DiT x2 Pt." (pretrain on motions, fine-tune on visual demos). The motion
            model's weights are copied; the conditioning columns of inputs the motion model did
            not see (cameras) start at zero, so the initial DiT predicts exactly what the motion
            model predicts. Read once, at the start of training.
        init_from_revision: Hub revision of ``init_from``.
    """

    init_from: str | None = None
    init_from_revision: str | None = None

    def validate_features(self) -> None:
        self._require_state_and_action()
