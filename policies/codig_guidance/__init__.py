from lerobot_policy_codig.codig_guidance.configuration_codig_guidance import CoDiGConfig

__all__ = ["CoDiGConfig"]
