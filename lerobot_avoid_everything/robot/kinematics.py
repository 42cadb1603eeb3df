"""Batched, differentiable forward kinematics of the Panda (pytorch-kinematics over the project's URDF).

`(B, 7)` joint angles in rad go in, `(B, 4, 4)` homogeneous poses in the base frame come out, on the device and
in the dtype of the input (float32 or float64). Gradients flow to `q` (pytorch-kinematics' analytical
Jacobian backward).
"""

from __future__ import annotations

from collections.abc import Sequence

import pytorch_kinematics as pk
import torch

from lerobot_avoid_everything._caching import tensor_cache
from lerobot_avoid_everything._validation import check_tensor
from lerobot_avoid_everything.robot.constants import DOF, EEF_FRAME, GEOMETRY_LINKS, JOINT_NAMES
from lerobot_avoid_everything.robot.description import FRAME_NAMES, urdf_text


@tensor_cache(maxsize=16)
def _chain(device: str, dtype: torch.dtype) -> pk.Chain:
    # pytorch-kinematics logs a warning per mesh it cannot resolve; meshes are irrelevant to kinematics.
    import logging

    logging.getLogger("pytorch_kinematics").setLevel(logging.ERROR)
    # Note: pytorch-kinematics parses URDF `rpy` in float32, so float64 FK carries ~2e-8 of rounding.
    chain = pk.build_chain_from_urdf(urdf_text().encode()).to(dtype=dtype, device=device)
    names = tuple(chain.get_joint_parameter_names())
    if names != JOINT_NAMES:  # the description and the chain must agree on joint order
        raise RuntimeError(f"pytorch-kinematics joint order {names} differs from {JOINT_NAMES}")
    return chain


def _frame_indices(chain: pk.Chain, frames: Sequence[str]) -> list[int]:
    unknown = [f for f in frames if f not in chain.frame_to_idx]
    if unknown:
        raise ValueError(f"`frames` has unknown frame(s) {unknown}; known frames: {', '.join(FRAME_NAMES)}")
    return [chain.frame_to_idx[f] for f in frames]


def forward_kinematics(q: torch.Tensor, frames: Sequence[str] = (EEF_FRAME,)) -> torch.Tensor:
    """Poses `T_base_frame` of the named frames: `q (B, 7)` -> `(B, len(frames), 4, 4)`."""
    check_tensor("q", q, (None, DOF))
    if isinstance(frames, str):
        frames = (frames,)
    chain = _chain(str(q.device), q.dtype)
    all_T = chain.forward_kinematics_tensor(q)  # (num_frames, B, 4, 4)
    idx = torch.as_tensor(_frame_indices(chain, frames), device=q.device)
    return all_T.index_select(0, idx).transpose(0, 1)


def frame_pose(q: torch.Tensor, frame: str = EEF_FRAME) -> torch.Tensor:
    """Pose `T_base_frame` of one frame: `q (B, 7)` -> `(B, 4, 4)`."""
    return forward_kinematics(q, (frame,))[:, 0]


def link_poses(q: torch.Tensor) -> torch.Tensor:
    """Poses of the geometry-carrying links (`constants.GEOMETRY_LINKS`, in order): `(B, 7)` -> `(B, 11, 4, 4)`."""
    return forward_kinematics(q, GEOMETRY_LINKS)


def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply poses `T (..., 4, 4)` to points `(..., N, 3)`."""
    return points @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]
