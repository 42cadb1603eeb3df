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
from lerobot_avoid_everything.robot.constants import DOF, GEOMETRY_LINKS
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
def _homogeneous_by_link(which: str, device: str, dtype: torch.dtype) -> torch.Tensor:
    """`(N, 4 L)`: point n's homogeneous coordinates in the four columns of its link, zeros elsewhere, so that
    one matmul with the stacked link poses moves every point by its own link."""
    points, link_ids = point_samples(which)
    out = np.zeros((len(points), 4 * len(GEOMETRY_LINKS)), dtype=np.float64)
    rows = np.arange(len(points))
    for j in range(3):
        out[rows, 4 * link_ids + j] = points[:, j]
    out[rows, 4 * link_ids + 3] = 1.0
    return torch.as_tensor(out, dtype=dtype, device=device)


def points_at_link_poses(
    T_base_links: torch.Tensor, which: PointSet = "robot", rows: torch.Tensor | None = None
) -> torch.Tensor:
    """The set's surface samples moved by the link poses `T_base_links (B, 11, 4, 4)` (`link_poses`), in the
    base frame: `(B, N, 3)`, or only the samples at `rows`."""
    B = check_tensor("T_base_links", T_base_links, (None, len(GEOMETRY_LINKS), 4, 4)).shape[0]
    points = _homogeneous_by_link(which, str(T_base_links.device), T_base_links.dtype)
    if rows is not None:
        points = points.index_select(0, rows)
    # (B, 3, 4 L) @ (4 L, N): one GEMM over all links and the batch, ~4 nonzero terms per output.
    T_rows = T_base_links[:, :, :3, :].permute(0, 2, 1, 3).reshape(B, 3, -1)
    return (T_rows @ points.T).transpose(1, 2)


def robot_points(q: torch.Tensor, which: PointSet = "robot") -> torch.Tensor:
    """The fixed surface samples at configurations `q (B, 7)`, in the base frame: `(B, N, 3)`."""
    check_tensor("q", q, (None, DOF))
    return points_at_link_poses(link_poses(q), which)


@tensor_cache(maxsize=32)
def _gripper_tensor(device: str, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(point_samples("gripper")[0], dtype=dtype, device=device)


def gripper_points(T_base_rightgripper: torch.Tensor) -> torch.Tensor:
    """The 128 open-gripper points placed at poses `(B, 4, 4)` of `right_gripper`: `(B, 128, 3)`."""
    T = check_tensor("T_base_rightgripper", T_base_rightgripper, (None, 4, 4))
    return transform_points(T, _gripper_tensor(str(T.device), T.dtype))
