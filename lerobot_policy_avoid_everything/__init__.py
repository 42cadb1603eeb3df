"""Discovery shim: LeRobot imports every installed distribution named `lerobot_policy_*` by that name.

Importing it registers the project's LeRobot plugins: the `avoid_everything` policy config and the
`avoid_everything` simulation env config and the `franka_panda` robot config; the rest of the package (MuJoCo included) loads on first use.
"""

import lerobot_avoid_everything.policy  # noqa: F401
import lerobot_avoid_everything.real.config_franka_panda  # noqa: F401
import lerobot_avoid_everything.sim.lerobot_env  # noqa: F401
