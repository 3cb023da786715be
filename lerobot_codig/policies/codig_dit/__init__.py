from lerobot_codig.policies.codig_dit.configuration_codig_dit import CoDiGDiTConfig

__all__ = ["CoDiGDiTConfig"]
