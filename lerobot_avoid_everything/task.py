"""The reaching task's definition (shared/reference/FACTS.md §7), below both the sim and the evaluation.

A problem is reached when the `right_gripper` frame is within `REACH_POSITION_M` and `REACH_ORIENTATION_DEG`
of the target pose; a rollout gets `EPISODE_LENGTH` steps. `DEFAULT_FPS` is the expert's timestep for new
datasets only: wherever a dataset exists, its `meta/info.json` says the rate (`dataset_fps`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

REACH_POSITION_M = 0.01
REACH_ORIENTATION_DEG = 15.0
EPISODE_LENGTH = 70  # steps of a rollout (the paper's protocol)
DEFAULT_FPS = 18  # dataset frames per second of new datasets: timestep 1/18 s ≈ the reference's 0.055 s


def pose_errors_batched(q: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """`right_gripper` position error (m) and geodesic orientation error (deg) of `q (B, 7)` against
    `target (B, 7)` (xyz + wxyz), on `q`'s device."""
    from lerobot_avoid_everything.geometry.transforms import quaternion_to_matrix
    from lerobot_avoid_everything.robot.constants import EEF_FRAME
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    T = frame_pose(q, EEF_FRAME)
    pos = (T[:, :3, 3] - target[:, :3]).norm(dim=-1)
    R = quaternion_to_matrix(target[:, 3:])
    cos = ((R.transpose(1, 2) @ T[:, :3, :3]).diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2
    return pos, torch.rad2deg(torch.arccos(cos.clamp(-1.0, 1.0)))


def pose_errors(qs: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and orientation error (deg) per configuration `(T, 7)` against one target `(7,)`."""
    q = torch.as_tensor(np.asarray(qs), dtype=torch.float64)
    tgt = torch.as_tensor(np.asarray(target), dtype=torch.float64)[None].expand(len(q), -1)
    pos, ori = pose_errors_batched(q, tgt)
    return pos.numpy(), ori.numpy()


def is_reached(position_error_m, orientation_error_deg):
    """The task's success test on errors of any shape (numpy, torch or floats)."""
    return (position_error_m < REACH_POSITION_M) & (orientation_error_deg < REACH_ORIENTATION_DEG)


def dataset_fps(root: str | Path) -> int:
    """The frame rate a LeRobotDataset at `root` was recorded at (`meta/info.json`)."""
    path = Path(root) / "meta" / "info.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {root} is not a LeRobotDataset root")
    fps = json.loads(path.read_text()).get("fps")
    if not isinstance(fps, (int, float)) or fps <= 0:
        raise ValueError(f"{path}: `fps` must be a positive number, got {fps!r}")
    return int(fps)
