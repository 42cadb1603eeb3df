"""Rigid transforms in the project's conventions: quaternions wxyz, poses as xyz + wxyz, 4x4 matrices.

Batched over any leading dimensions, differentiable, any device; the same functions serve scene primitives
(`observation.scene.*`) and target poses (`observation.target`).
"""

from __future__ import annotations

import numpy as np
import torch

from lerobot_avoid_everything._validation import check_tensor


def quaternion_to_matrix(quaternion_wxyz: torch.Tensor) -> torch.Tensor:
    """Unit quaternions `(..., 4)` wxyz -> rotation matrices `(..., 3, 3)` (normalised first)."""
    q = check_tensor("quaternion_wxyz", quaternion_wxyz, (..., 4))
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices `(..., 3, 3)` -> unit quaternions `(..., 4)` wxyz with w >= 0."""
    check_tensor("R", R, (..., 3, 3))
    m = R
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Shepperd's method: pick the largest of 4w², 4x², 4y², 4z² for numerical stability.
    cands = torch.stack(
        [
            1 + trace,
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        dim=-1,
    )
    best = cands.argmax(dim=-1, keepdim=True)
    s = 2 * cands.gather(-1, best).clamp_min(1e-12).sqrt()[..., 0]  # = 4 * the largest component
    w_b = torch.stack(
        [
            s / 4,
            (m[..., 2, 1] - m[..., 1, 2]) / s,
            (m[..., 0, 2] - m[..., 2, 0]) / s,
            (m[..., 1, 0] - m[..., 0, 1]) / s,
        ],
        -1,
    )
    x_b = torch.stack(
        [
            (m[..., 2, 1] - m[..., 1, 2]) / s,
            s / 4,
            (m[..., 0, 1] + m[..., 1, 0]) / s,
            (m[..., 0, 2] + m[..., 2, 0]) / s,
        ],
        -1,
    )
    y_b = torch.stack(
        [
            (m[..., 0, 2] - m[..., 2, 0]) / s,
            (m[..., 0, 1] + m[..., 1, 0]) / s,
            s / 4,
            (m[..., 1, 2] + m[..., 2, 1]) / s,
        ],
        -1,
    )
    z_b = torch.stack(
        [
            (m[..., 1, 0] - m[..., 0, 1]) / s,
            (m[..., 0, 2] + m[..., 2, 0]) / s,
            (m[..., 1, 2] + m[..., 2, 1]) / s,
            s / 4,
        ],
        -1,
    )
    q = torch.stack([w_b, x_b, y_b, z_b], dim=-2).gather(-2, best[..., None].expand(*best.shape[:-1], 1, 4))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def pose_to_matrix(pose: torch.Tensor) -> torch.Tensor:
    """Poses `(..., 7)` as xyz + quaternion wxyz -> homogeneous matrices `(..., 4, 4)`."""
    check_tensor("pose", pose, (..., 7))
    T = torch.zeros(*pose.shape[:-1], 4, 4, dtype=pose.dtype, device=pose.device)
    T[..., :3, :3] = quaternion_to_matrix(pose[..., 3:])
    T[..., :3, 3] = pose[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_to_pose(T: torch.Tensor) -> torch.Tensor:
    """Homogeneous matrices `(..., 4, 4)` -> poses `(..., 7)` xyz + quaternion wxyz."""
    check_tensor("T", T, (..., 4, 4))
    return torch.cat([T[..., :3, 3], matrix_to_quaternion(T[..., :3, :3])], dim=-1)


def pose_from_axes(position: np.ndarray, x_axis: np.ndarray, z_axis: np.ndarray) -> np.ndarray:
    """One 4x4 pose (numpy) whose z axis is `z_axis` (the approach direction) and x axis is `x_axis` made
    orthogonal to it: how grasp targets are written."""
    z = z_axis / np.linalg.norm(z_axis)
    x = x_axis - np.dot(x_axis, z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, position
    return T
