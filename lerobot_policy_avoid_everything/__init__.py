"""Discovery shim: LeRobot imports every installed distribution named `lerobot_policy_*` by that name.

Importing it registers the project's LeRobot plugins (the `avoid_everything` policy config) by importing
`lerobot_avoid_everything.policy`; the rest of the package loads on first use.
"""

import lerobot_avoid_everything.policy  # noqa: F401
