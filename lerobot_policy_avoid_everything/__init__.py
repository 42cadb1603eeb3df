"""Discovery shim: LeRobot imports every installed distribution named `lerobot_policy_*` by that name.

Importing it imports `lerobot_avoid_everything`, which registers the project's LeRobot plugins.
"""

import lerobot_avoid_everything  # noqa: F401
