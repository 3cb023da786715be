"""Import name for LeRobot's plugin discovery.

LeRobot imports every installed distribution whose name starts with ``lerobot_policy_``; importing
``lerobot_codig`` registers the CoDiG policy types and env types with LeRobot's factories.
"""

import lerobot_codig  # noqa: F401
