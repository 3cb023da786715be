from lerobot_policy_codig.codig_dit.configuration_codig_dit import CoDiGDiTConfig

__all__ = ["CoDiGDiTConfig"]
