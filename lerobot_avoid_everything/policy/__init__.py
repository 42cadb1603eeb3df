"""The LeRobot plugin: `AvoidEverythingConfig` (type `avoid_everything`), `AvoidEverythingPolicy`, processors.

Importing this package registers the config with LeRobot; the modeling module is imported by LeRobot's
factory when a policy is built.
"""

from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig

__all__ = ["AvoidEverythingConfig"]
