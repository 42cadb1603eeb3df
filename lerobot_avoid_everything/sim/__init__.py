"""MuJoCo simulation of the Panda reaching task: model, depth camera, gymnasium environments.

Importing this package registers `AvoidEverything/<family>-v0` for every scene family with gymnasium.
"""

from __future__ import annotations

import gymnasium as gym

from lerobot_avoid_everything.scenes.families import FAMILIES

for _family in FAMILIES:
    if f"AvoidEverything/{_family}-v0" not in gym.registry:
        gym.register(
            id=f"AvoidEverything/{_family}-v0",
            entry_point="lerobot_avoid_everything.sim.env:AvoidEverythingEnv",
            kwargs={"task": _family},
        )
