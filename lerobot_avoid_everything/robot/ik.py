"""Analytic inverse kinematics of the Panda for `right_gripper` poses (frankik; He & Liu 2021, free q7).

frankik's `ik` solves for the flange pose `T_base_link8` (its `fk`, by contrast, returns the hand's TCP), so
`right_gripper` targets are converted by the fixed `link8 -> right_gripper` offset read off the description. For each pose,
q7 is swept over its range and every solution frankik returns for each q7 that lies inside the joint limits
is kept.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from lerobot_avoid_everything._validation import check_array
from lerobot_avoid_everything.robot.constants import DOF, JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER, NEUTRAL_CONFIG


@functools.lru_cache(maxsize=1)
def _T_rightgripper_link8() -> np.ndarray:
    from lerobot_avoid_everything.robot.kinematics import forward_kinematics

    q = torch.as_tensor(NEUTRAL_CONFIG, dtype=torch.float64)[None]
    T_link8, T_rg = forward_kinematics(q, ("panda_link8", "right_gripper"))[0].numpy()
    return np.linalg.inv(T_rg) @ T_link8


def inverse_kinematics(
    T_base_rightgripper: np.ndarray | torch.Tensor,
    num_q7_samples: int = 32,
    limit_tolerance: float = 0.0,
) -> list[np.ndarray]:
    """All IK solutions inside the joint limits for each pose.

    Args:
        T_base_rightgripper: `(B, 4, 4)` target poses of `right_gripper` in the base frame.
        num_q7_samples: how many values of q7, evenly spaced over its limits, to solve for.
        limit_tolerance: solutions may exceed the limits by this much (rad) before being dropped.
    Returns:
        A list of B float64 arrays of shape `(S_b, 7)`, S_b >= 0, ordered by distance to the neutral pose.
    """
    T = check_array("T_base_rightgripper", T_base_rightgripper, (None, 4, 4))
    if num_q7_samples < 1:
        raise ValueError(f"`num_q7_samples` must be >= 1, got {num_q7_samples}")
    import frankik

    rot = T[:, :3, :3]
    if not np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-4):
        raise ValueError("`T_base_rightgripper` must hold rigid transforms (orthonormal rotation blocks)")
    T_link8 = T @ _T_rightgripper_link8()
    q7_values = np.linspace(JOINT_LIMITS_LOWER[6], JOINT_LIMITS_UPPER[6], num_q7_samples)
    lo, hi = JOINT_LIMITS_LOWER - limit_tolerance, JOINT_LIMITS_UPPER + limit_tolerance
    out = []
    for pose in T_link8:
        sols = [frankik.ik_full(pose, NEUTRAL_CONFIG, float(q7)) for q7 in q7_values]
        qs = np.concatenate(sols, axis=0) if sols else np.empty((0, DOF))
        qs = qs[np.isfinite(qs).all(axis=1)]
        qs = qs[((qs >= lo) & (qs <= hi)).all(axis=1)]
        qs = qs[np.argsort(np.linalg.norm(qs - NEUTRAL_CONFIG, axis=1), kind="stable")]
        out.append(qs)
    return out
