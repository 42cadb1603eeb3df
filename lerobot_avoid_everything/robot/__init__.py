"""The Franka Panda as data and functions: constants, description, kinematics, IK, surface points, spheres.

One source of truth: every other module takes joint limits, frames, spheres and point samples from here.
Submodules are imported on first attribute access so that `import lerobot_avoid_everything.robot` stays cheap.
"""

from __future__ import annotations

import importlib

from lerobot_avoid_everything.robot.constants import (
    ACCELERATION_LIMITS,
    BASE_FRAME,
    DOF,
    EEF_FRAME,
    FINGER_OPENING,
    GEOMETRY_LINKS,
    JOINT_LIMITS_LOWER,
    JOINT_LIMITS_UPPER,
    JOINT_NAMES,
    NEUTRAL_CONFIG,
    VELOCITY_LIMITS,
    clamp_to_limits,
    joint_limits,
    normalize_joints,
    unnormalize_joints,
    within_limits,
)

_LAZY = {
    "forward_kinematics": "kinematics",
    "frame_pose": "kinematics",
    "link_poses": "kinematics",
    "inverse_kinematics": "ik",
    "robot_points": "points",
    "gripper_points": "points",
    "point_samples": "points",
    "sphere_model": "spheres",
    "sphere_centers": "spheres",
    "panda_spec": "mujoco_model",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ACCELERATION_LIMITS",
    "BASE_FRAME",
    "DOF",
    "EEF_FRAME",
    "FINGER_OPENING",
    "GEOMETRY_LINKS",
    "JOINT_LIMITS_LOWER",
    "JOINT_LIMITS_UPPER",
    "JOINT_NAMES",
    "NEUTRAL_CONFIG",
    "VELOCITY_LIMITS",
    "clamp_to_limits",
    "joint_limits",
    "normalize_joints",
    "unnormalize_joints",
    "within_limits",
    *_LAZY,
]
