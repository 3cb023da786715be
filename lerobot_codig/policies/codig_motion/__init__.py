from lerobot_codig.policies.codig_motion.configuration_codig_motion import CoDiGMotionConfig

__all__ = ["CoDiGMotionConfig"]
