from lerobot_codig.policies.codig_guidance.configuration_codig_guidance import CoDiGConfig

__all__ = ["CoDiGConfig"]
