"""The Panda's two collision sphere sets (shipped data, fitted by `spherize.py`) and their motion by kinematics.

- The scene set decides every robot-versus-obstacle question of the project (the planner's checker, the torch
  checks of ROPE and the metrics, the OctoMap baseline): many small spheres fitted to the links' convex hulls,
  none reaching more than a few millimetres beyond them (`report["scene"]["protrusion_bound_mm"]`).
- The self set decides self-collision only, through its listed pairs (not on the same rigid body or adjacent
  links, not touching at the neutral pose): a few conservative spheres per link keep that list short.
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
SPHERE_SETS = ("scene", "self")
CLUSTER_SIZE = 16  # spheres per cluster: ~16 tests behind one bound, ~12 bounds per link of the scene set


@dataclass(frozen=True)
class SphereSet:
    centers: np.ndarray  # (S, 3) float64, in the frame of each sphere's link
    radii: np.ndarray  # (S,) float64, m
    link_ids: np.ndarray  # (S,) int64, index into constants.GEOMETRY_LINKS, non-decreasing

    @property
    def num_spheres(self) -> int:
        return len(self.radii)


@dataclass(frozen=True)
class SphereModel:
    scene: SphereSet
    self_set: SphereSet
    self_pairs: np.ndarray  # (P, 2) int64 indices into `self_set`, tested for self-collision
    report: dict  # the fitting tool's coverage and protrusion figures, per set

    def sphere_set(self, which: str) -> SphereSet:
        if which not in SPHERE_SETS:
            raise ValueError(f"`which` must be one of {SPHERE_SETS}, got {which!r}")
        return self.scene if which == "scene" else self.self_set


def _sphere_set(rows: list[dict], key: str) -> SphereSet:
    try:
        link_ids = np.array([GEOMETRY_LINKS.index(s["link"]) for s in rows], dtype=np.int64)
    except ValueError as exc:
        raise RuntimeError(f"{SPHERES_PATH}: `{key}` has a sphere on a link without geometry: {exc}") from exc
    if np.any(np.diff(link_ids) < 0):
        raise RuntimeError(f"{SPHERES_PATH}: `{key}` must be grouped by link in kinematic order")
    return SphereSet(
        centers=np.array([s["center"] for s in rows], dtype=np.float64).reshape(-1, 3),
        radii=np.array([s["radius"] for s in rows], dtype=np.float64),
        link_ids=link_ids,
    )


@dataclass(frozen=True)
class SphereClusters:
    """Spatial clusters of a set's spheres, each with a bounding sphere on its link: a checker tests a bound
    first and the members only when the bound comes close (`collision.fast`, `collision.batched`)."""

    labels: np.ndarray  # (S,) int64 cluster of each sphere; clusters are numbered link by link
    centers: np.ndarray  # (C, 3) bound centres, link frame
    radii: np.ndarray  # (C,) bound radii: every member sphere lies inside
    link_ids: np.ndarray  # (C,) int64, non-decreasing


def bounding_sphere(centers: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, float]:
    """`(centre (3,), radius)`: a sphere around the mean centre enclosing every sphere given."""
    centre = centers.mean(axis=0)
    return centre, float((np.linalg.norm(centers - centre, axis=1) + radii).max())


def cluster_spheres(spheres: SphereSet, size: int = CLUSTER_SIZE, iterations: int = 10) -> SphereClusters:
    """k-means of each link's sphere centres (about `size` per cluster) from a farthest-point start:
    deterministic, so every process builds the same clusters."""
    import fpsample

    labels = np.empty(spheres.num_spheres, dtype=np.int64)
    centers, radii, link_ids = [], [], []
    for link in np.unique(spheres.link_ids):
        mine = np.flatnonzero(spheres.link_ids == link)
        pts = spheres.centers[mine]
        k = int(np.clip(round(len(mine) / size), 1, len(mine)))
        means = pts[fpsample.fps_sampling(pts, k, start_idx=0)] if k > 1 else pts.mean(axis=0, keepdims=True)
        for _ in range(iterations if k > 1 else 0):
            local = np.argmin(np.linalg.norm(pts[:, None] - means[None], axis=-1), axis=1)
            means = np.stack([pts[local == c].mean(axis=0) if (local == c).any() else means[c] for c in range(k)])
        local = np.argmin(np.linalg.norm(pts[:, None] - means[None], axis=-1), axis=1)
        for c in np.unique(local):
            members = mine[local == c]
            centre, radius = bounding_sphere(spheres.centers[members], spheres.radii[members])
            labels[members] = len(centers)
            centers.append(centre)
            radii.append(radius)
            link_ids.append(link)
    return SphereClusters(labels, np.array(centers), np.array(radii), np.array(link_ids, dtype=np.int64))


@functools.lru_cache(maxsize=1)
def scene_clusters() -> SphereClusters:
    """The clusters of the shipped scene set."""
    return cluster_spheres(sphere_model().scene)


@functools.lru_cache(maxsize=1)
def sphere_model() -> SphereModel:
    data = json.loads(SPHERES_PATH.read_text())
    return SphereModel(
        scene=_sphere_set(data["spheres"], "spheres"),
        self_set=_sphere_set(data["self_spheres"], "self_spheres"),
        self_pairs=np.array(data["self_collision_pairs"], dtype=np.int64).reshape(-1, 2),
        report=data["report"],
    )


@tensor_cache(maxsize=32)
def sphere_tensors(
    device: str, dtype: torch.dtype, which: str = "scene"
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`(centers (S, 3), radii (S,), link_ids (S,))` of a set as tensors on a device (cached; read-only)."""
    m = sphere_model().sphere_set(which)
    return (
        torch.as_tensor(m.centers, dtype=dtype, device=device),
        torch.as_tensor(m.radii, dtype=dtype, device=device),
        torch.as_tensor(m.link_ids, device=device),
    )


@tensor_cache(maxsize=32)
def cluster_tensors(device: str, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """`(centers (C, 3), radii (C,), link_ids (C,), labels (S,))` of the scene set's clusters (cached; read-only)."""
    c = scene_clusters()
    return (
        torch.as_tensor(c.centers, dtype=dtype, device=device),
        torch.as_tensor(c.radii, dtype=dtype, device=device),
        torch.as_tensor(c.link_ids, device=device),
        torch.as_tensor(c.labels, device=device),
    )


def points_on_links(T_base_links: torch.Tensor, points_link: torch.Tensor, link_ids: torch.Tensor) -> torch.Tensor:
    """Link-frame points `(N, 3)` (each on link `link_ids[n]`) into the base frame at link poses `(B, L, 4, 4)`."""
    R = T_base_links[..., :3, :3].index_select(1, link_ids)
    t = T_base_links[..., :3, 3].index_select(1, link_ids)
    return torch.einsum("bsij,sj->bsi", R, points_link) + t


def sphere_centers(q: torch.Tensor, which: str = "scene") -> torch.Tensor:
    """Centres of a set's spheres at configurations `q (B, 7)`, base frame: `(B, S, 3)` (radii: `sphere_tensors`)."""
    check_tensor("q", q, (None, DOF))
    centers, _, link_ids = sphere_tensors(str(q.device), q.dtype, which)
    return points_on_links(link_poses(q), centers, link_ids)
