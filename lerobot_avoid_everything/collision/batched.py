"""Robot-versus-scene and self-collision of the sphere model, batched over configurations in torch.

For losses and metrics: differentiable, any device, `(B, 7)` configurations against `(B, K, 10)` / `(B, M, 9)`
scenes (one scene per configuration). A sphere collides when its clearance (the signed distance of its centre
to the scene minus its radius) is below the margin.
"""

from __future__ import annotations

import torch

from lerobot_avoid_everything._caching import tensor_cache
from lerobot_avoid_everything._validation import check_tensor
from lerobot_avoid_everything.geometry.scene import check_scene
from lerobot_avoid_everything.geometry.sdf import scene_sdf
from lerobot_avoid_everything.robot.constants import DOF, GEOMETRY_LINKS, SCENE_COLLISION_LINKS
from lerobot_avoid_everything.robot.spheres import sphere_centers, sphere_model, sphere_tensors


def sphere_clearances(q: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
    """Clearance of every collision sphere to the scene, m: `(B, S)` (negative = penetrating).

    Spheres on links outside `SCENE_COLLISION_LINKS` (the base) get +inf.
    """
    check_tensor("q", q, (None, DOF))
    check_scene(cuboids, cylinders, batch=q.shape[0])
    centers = sphere_centers(q.to(cuboids.dtype))
    _, radii, _ = sphere_tensors(str(q.device), cuboids.dtype)
    clearance = scene_sdf(centers, cuboids, cylinders) - radii
    return clearance.masked_fill(~_scene_sphere_mask(str(q.device)), float("inf"))


@tensor_cache(maxsize=8)
def _scene_sphere_mask(device: str) -> torch.Tensor:
    ids = [GEOMETRY_LINKS.index(n) for n in SCENE_COLLISION_LINKS]
    return torch.isin(torch.as_tensor(sphere_model().link_ids, device=device), torch.tensor(ids, device=device))


def scene_clearance(q: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
    """Smallest sphere clearance per configuration: `(B,)`, m."""
    return sphere_clearances(q, cuboids, cylinders).amin(dim=-1)


def scene_collision(
    q: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor, margin: float = 0.0
) -> torch.Tensor:
    """`(B,)` bool: some sphere is closer than `margin` (m) to the scene."""
    return scene_clearance(q, cuboids, cylinders) < margin


@tensor_cache(maxsize=8)
def _pair_tensors(device: str) -> tuple[torch.Tensor, torch.Tensor]:
    pairs = torch.as_tensor(sphere_model().self_pairs, device=device)
    return pairs[:, 0], pairs[:, 1]


def self_clearance(q: torch.Tensor) -> torch.Tensor:
    """Smallest gap between the self-collision sphere pairs per configuration: `(B,)`, m."""
    check_tensor("q", q, (None, DOF))
    centers = sphere_centers(q)
    _, radii, _ = sphere_tensors(str(q.device), q.dtype)
    i, j = _pair_tensors(str(q.device))
    gap = (centers.index_select(1, i) - centers.index_select(1, j)).norm(dim=-1) - radii[i] - radii[j]
    return gap.amin(dim=-1)


def self_collision(q: torch.Tensor) -> torch.Tensor:
    """`(B,)` bool: some self-collision sphere pair overlaps."""
    return self_clearance(q) < 0.0
