from lerobot_policy_codig.codig_motion.configuration_codig_motion import CoDiGMotionConfig

__all__ = ["CoDiGMotionConfig"]
