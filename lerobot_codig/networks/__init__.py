"""Networks, independent of LeRobot: the action DiT and the observation encoders."""

from lerobot_codig.networks.dit import DIT_PRESETS, ActionDiT, DiTSize
from lerobot_codig.networks.observation_encoder import ObservationEncoder

__all__ = ["DIT_PRESETS", "ActionDiT", "DiTSize", "ObservationEncoder"]
