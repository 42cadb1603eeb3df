"""The fixed robot surface samples (shipped data) and their motion by forward kinematics.

Sets (see `surface_samples.py`, which generated them): `robot` 2,048 points on all links, `loss` 1,024 points
without link0, `gripper` 128 points of the open gripper in the `right_gripper` frame. Points keep their order
forever: the Mπformer learns one embedding per robot point index.
"""

from __future__ import annotations

import functools
from typing import Literal

import numpy as np
import torch

from lerobot_avoid_everything._caching import tensor_cache
from lerobot_avoid_everything._validation import check_tensor
from lerobot_avoid_everything.robot.constants import DOF
from lerobot_avoid_everything.robot.description import ASSETS_DIR
from lerobot_avoid_everything.robot.kinematics import link_poses, transform_points

PointSet = Literal["robot", "loss"]
POINTS_PATH = ASSETS_DIR / "robot_points.npz"


@functools.lru_cache(maxsize=1)
def _load() -> dict[str, np.ndarray]:
    with np.load(POINTS_PATH) as data:
        return {k: data[k] for k in data.files}


def point_samples(which: str) -> tuple[np.ndarray, np.ndarray]:
    """`(points (N, 3) float32 in their link frames, link_ids (N,) int64)` of a set: robot, loss or gripper."""
    data = _load()
    if f"{which}_points" not in data:
        raise ValueError(f"`which` must be 'robot', 'loss' or 'gripper', got {which!r}")
    return data[f"{which}_points"], data[f"{which}_link_ids"]


@tensor_cache(maxsize=32)
def _grouped(which: str, device: str, dtype: torch.dtype) -> tuple[tuple[int, torch.Tensor], ...]:
    # Points are stored grouped by link, so one matmul per link moves them all; order is preserved.
    points, link_ids = point_samples(which)
    if np.any(np.diff(link_ids) < 0):
        raise RuntimeError(f"{POINTS_PATH}: the {which!r} set is not grouped by link")
    groups = []
    for lid in np.unique(link_ids):
        groups.append((int(lid), torch.as_tensor(points[link_ids == lid], dtype=dtype, device=device)))
    return tuple(groups)


def robot_points(q: torch.Tensor, which: PointSet = "robot") -> torch.Tensor:
    """The fixed surface samples at configurations `q (B, 7)`, in the base frame: `(B, N, 3)`."""
    check_tensor("q", q, (None, DOF))
    T = link_poses(q)  # (B, 11, 4, 4)
    groups = _grouped(which, str(q.device), q.dtype)
    return torch.cat([transform_points(T[:, lid], pts) for lid, pts in groups], dim=1)


@tensor_cache(maxsize=32)
def _gripper_tensor(device: str, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(point_samples("gripper")[0], dtype=dtype, device=device)


def gripper_points(T_base_rightgripper: torch.Tensor) -> torch.Tensor:
    """The 128 open-gripper points placed at poses `(B, 4, 4)` of `right_gripper`: `(B, 128, 3)`."""
    T = check_tensor("T_base_rightgripper", T_base_rightgripper, (None, 4, 4))
    return transform_points(T, _gripper_tensor(str(T.device), T.dtype))
