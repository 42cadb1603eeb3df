"""Numbers that define the Franka Emika Panda for this project: joint names, limits, neutral pose, frames.

Every other module imports these; nothing else in the project writes a Panda number down. Values are the
published Panda limits as used by Avoid Everything and MπNets (shared/reference/FACTS.md §1).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from lerobot_avoid_everything._validation import check_tensor

DOF = 7
JOINT_NAMES: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, DOF + 1))

# Joint limits used for normalisation, planning and metrics (rad).
JOINT_LIMITS_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
JOINT_LIMITS_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
VELOCITY_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])  # rad/s
ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])  # rad/s²

NEUTRAL_CONFIG = np.array([-0.01779, -0.76012, 0.01978, -2.34205, 0.02984, 1.54119, 0.75345])

# The gripper is held open for the whole project (both papers do the same).
FINGER_OPENING = 0.04  # m, each finger

# Frames. `right_gripper` is the end-effector frame of targets, metrics and IK.
BASE_FRAME = "panda_link0"
EEF_FRAME = "right_gripper"
GRASPTARGET_FRAME = "panda_grasptarget"
# Links that carry geometry, in kinematic order. Indices into this tuple are the "link ids" of points and
# spheres everywhere in the project.
GEOMETRY_LINKS: tuple[str, ...] = (
    "panda_link0",
    "panda_link1",
    "panda_link2",
    "panda_link3",
    "panda_link4",
    "panda_link5",
    "panda_link6",
    "panda_link7",
    "panda_hand",
    "panda_leftfinger",
    "panda_rightfinger",
)
# Links checked against obstacles. link0 is bolted to the world: an obstacle touching it is a property of the
# scene, not of a motion (and the floor slab under the robot touches it by construction).
SCENE_COLLISION_LINKS: tuple[str, ...] = GEOMETRY_LINKS[1:]
RIGHT_GRIPPER_FROM_HAND_Z = 0.10  # m, right_gripper = hand · Tz(0.10) · Rz(π)
HAND_FROM_LINK8_YAW = -math.pi / 4


# The expert plans, and problems are sampled, inside this share of each joint range (appendix B).
PLANNING_RANGE_FRACTION = 0.95


def joint_range(fraction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Joint limits shrunk about their centres to `fraction` of the range (`PLANNING_RANGE_FRACTION` for the expert)."""
    mid = (JOINT_LIMITS_LOWER + JOINT_LIMITS_UPPER) / 2
    half = (JOINT_LIMITS_UPPER - JOINT_LIMITS_LOWER) / 2 * fraction
    return mid - half, mid + half


def joint_limits(like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The joint limits `(7,), (7,)` in `like`'s dtype and on its device."""
    lo = torch.as_tensor(JOINT_LIMITS_LOWER, dtype=like.dtype, device=like.device)
    hi = torch.as_tensor(JOINT_LIMITS_UPPER, dtype=like.dtype, device=like.device)
    return lo, hi


def clamp_to_limits(q):
    """`q (..., 7)` clamped into the joint limits: a numpy array for a numpy array (or a sequence), a tensor
    for a tensor (differentiable inside the limits)."""
    if isinstance(q, torch.Tensor):
        check_tensor("q", q, (..., DOF))
        return torch.clamp(q, *joint_limits(q))
    q = np.asarray(q)
    if q.shape[-1:] != (DOF,):
        raise ValueError(f"`q` must have shape (..., {DOF}), got {q.shape}")
    return np.clip(q, JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER)


def normalize_joints(q: torch.Tensor) -> torch.Tensor:
    """Map joint angles `(..., 7)` in rad to [-1, 1] by the fixed limits: `2 (q - lo) / (hi - lo) - 1`."""
    check_tensor("q", q, (..., DOF))
    lo, hi = joint_limits(q)
    return 2.0 * (q - lo) / (hi - lo) - 1.0


def unnormalize_joints(q_normalized: torch.Tensor) -> torch.Tensor:
    """Inverse of `normalize_joints`: `(..., 7)` in [-1, 1] to joint angles in rad."""
    check_tensor("q_normalized", q_normalized, (..., DOF))
    lo, hi = joint_limits(q_normalized)
    return (q_normalized + 1.0) * 0.5 * (hi - lo) + lo


def within_limits(q: torch.Tensor, tolerance: float = 0.0) -> torch.Tensor:
    """`(..., 7)` -> `(...,)` bool: every joint inside [lo - tolerance, hi + tolerance]."""
    check_tensor("q", q, (..., DOF))
    lo, hi = joint_limits(q)
    return ((q >= lo - tolerance) & (q <= hi + tolerance)).all(dim=-1)
