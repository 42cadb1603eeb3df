"""The Panda's collision spheres (shipped data, fitted by `spherize.py`) and their motion by forward kinematics.

One set serves scene collision (expert, losses, metrics) and self-collision; self-collision tests only the
listed sphere pairs (not on the same rigid body or adjacent links, not touching at the neutral pose).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass

import numpy as np
import torch

from lerobot_avoid_everything._caching import tensor_cache
from lerobot_avoid_everything._validation import check_tensor
from lerobot_avoid_everything.robot.constants import DOF, GEOMETRY_LINKS
from lerobot_avoid_everything.robot.description import ASSETS_DIR
from lerobot_avoid_everything.robot.kinematics import link_poses

SPHERES_PATH = ASSETS_DIR / "collision_spheres.json"


@dataclass(frozen=True)
class SphereModel:
    centers: np.ndarray  # (S, 3) float64, in the frame of each sphere's link
    radii: np.ndarray  # (S,) float64, m
    link_ids: np.ndarray  # (S,) int64, index into constants.GEOMETRY_LINKS, non-decreasing
    self_pairs: np.ndarray  # (P, 2) int64 sphere indices tested for self-collision
    report: dict  # the fitting tool's coverage and protrusion figures

    @property
    def num_spheres(self) -> int:
        return len(self.radii)


@functools.lru_cache(maxsize=1)
def sphere_model() -> SphereModel:
    data = json.loads(SPHERES_PATH.read_text())
    try:
        link_ids = np.array([GEOMETRY_LINKS.index(s["link"]) for s in data["spheres"]], dtype=np.int64)
    except ValueError as exc:
        raise RuntimeError(f"{SPHERES_PATH}: sphere on a link without geometry: {exc}") from exc
    if np.any(np.diff(link_ids) < 0):
        raise RuntimeError(f"{SPHERES_PATH}: spheres must be grouped by link in kinematic order")
    return SphereModel(
        centers=np.array([s["center"] for s in data["spheres"]], dtype=np.float64),
        radii=np.array([s["radius"] for s in data["spheres"]], dtype=np.float64),
        link_ids=link_ids,
        self_pairs=np.array(data["self_collision_pairs"], dtype=np.int64).reshape(-1, 2),
        report=data["report"],
    )


@tensor_cache(maxsize=32)
def sphere_tensors(device: str, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`(centers (S, 3), radii (S,), link_ids (S,))` as tensors on a device (cached; treat as read-only)."""
    m = sphere_model()
    return (
        torch.as_tensor(m.centers, dtype=dtype, device=device),
        torch.as_tensor(m.radii, dtype=dtype, device=device),
        torch.as_tensor(m.link_ids, device=device),
    )


def sphere_centers(q: torch.Tensor) -> torch.Tensor:
    """Sphere centres at configurations `q (B, 7)` in the base frame: `(B, S, 3)` (radii: `sphere_tensors`)."""
    check_tensor("q", q, (None, DOF))
    centers, _, link_ids = sphere_tensors(str(q.device), q.dtype)
    T = link_poses(q).index_select(1, link_ids)  # (B, S, 4, 4)
    return (T[..., :3, :3] @ centers[None, :, :, None])[..., 0] + T[..., :3, 3]
