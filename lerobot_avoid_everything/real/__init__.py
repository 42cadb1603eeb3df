"""The real arm through LeRobot: the `franka_panda` robot (franky-control), depth cameras to the policy's
obstacle cloud, the safety layer every command passes, and the reactive reaching loop.

Submodules load on first use; `config_franka_panda` (imported by the discovery shim) needs only LeRobot.
"""


def __getattr__(name: str):
    # LeRobot's robot and camera factories look a config's device class up in the config module's parent package.
    if name == "ReplayDepthCamera":
        from lerobot_avoid_everything.real.cameras import ReplayDepthCamera

        return ReplayDepthCamera
    if name == "FrankaPanda":
        from lerobot_avoid_everything.real.franka_panda import FrankaPanda

        return FrankaPanda
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
