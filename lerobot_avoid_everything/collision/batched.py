"""Robot-versus-scene and self-collision of the sphere model, batched over configurations in torch.

For losses and metrics: differentiable, any device, `(B, 7)` configurations against `(B, K, 10)` / `(B, M, 9)`
scenes (one scene per configuration). A sphere of the scene set collides when its clearance (the signed
distance of its centre to the scene minus its radius) is below the margin; self-collision uses the self set's
pairs (`robot.spheres`). Same sets and verdicts as the planner's checker (`collision.fast`).
"""

from __future__ import annotations

import torch

from lerobot_avoid_everything._caching import tensor_cache
from lerobot_avoid_everything._validation import check_tensor
from lerobot_avoid_everything.geometry.scene import check_scene
from lerobot_avoid_everything.geometry.sdf import scene_sdf
from lerobot_avoid_everything.robot.constants import DOF, GEOMETRY_LINKS, SCENE_COLLISION_LINKS
from lerobot_avoid_everything.robot.kinematics import link_poses
from lerobot_avoid_everything.robot.spheres import (
    cluster_tensors,
    points_on_links,
    sphere_centers,
    sphere_model,
    sphere_tensors,
)

EXACT_BELOW = 0.05  # m; larger clearances come back as lower bounds that are themselves >= this


def sphere_clearances(
    q: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor, exact_below: float = EXACT_BELOW
) -> torch.Tensor:
    """Clearance of every scene-set sphere to the scene, m: `(B, S)` (negative = penetrating).

    Exact below `exact_below` (m); a larger value is a lower bound of the clearance, itself at least
    `exact_below`, which is all a decision or hinge at a smaller threshold needs. Clusters first, as the
    planner's checker: a cluster whose bound is `exact_below` clear of the scene gives its members that bound,
    and only the other spheres are measured, so the cost follows the spheres near obstacles rather than all
    1,261. Spheres on links outside `SCENE_COLLISION_LINKS` (the base) get +inf.
    """
    check_tensor("q", q, (None, DOF))
    check_scene(cuboids, cylinders, batch=q.shape[0])
    q = q.to(cuboids.dtype)
    device = str(q.device)
    T = link_poses(q)
    sphere_local, radii, sphere_links = sphere_tensors(device, cuboids.dtype, "scene")
    cluster_local, cluster_radii, cluster_links, labels = cluster_tensors(device, cuboids.dtype)
    bound = scene_sdf(points_on_links(T, cluster_local, cluster_links), cuboids, cylinders) - cluster_radii
    clearance = bound.index_select(1, labels)  # (B, S) lower bounds
    b, s = (clearance < exact_below).nonzero(as_tuple=True)
    if len(b):
        # Each near sphere against its own configuration's scene: a batch of one-point problems. Only the near
        # spheres are moved to the base frame.
        T_near = T[b, sphere_links[s]]  # (P, 4, 4)
        centers = (T_near[:, :3, :3] @ sphere_local[s, :, None])[..., 0] + T_near[:, :3, 3]
        exact = scene_sdf(centers[:, None], cuboids[b], cylinders[b])[:, 0] - radii[s]
        clearance = clearance.index_put((b, s), exact)
    return clearance.masked_fill(~_scene_sphere_mask(device), float("inf"))


@tensor_cache(maxsize=8)
def _scene_sphere_mask(device: str) -> torch.Tensor:
    ids = [GEOMETRY_LINKS.index(n) for n in SCENE_COLLISION_LINKS]
    return torch.isin(torch.as_tensor(sphere_model().scene.link_ids, device=device), torch.tensor(ids, device=device))


def scene_clearance(
    q: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor, exact_below: float = EXACT_BELOW
) -> torch.Tensor:
    """Smallest sphere clearance per configuration: `(B,)`, m (exact below `exact_below`, as `sphere_clearances`)."""
    return sphere_clearances(q, cuboids, cylinders, exact_below).amin(dim=-1)


def scene_collision(
    q: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor, margin: float = 0.0
) -> torch.Tensor:
    """`(B,)` bool: some sphere is closer than `margin` (m) to the scene."""
    return scene_clearance(q, cuboids, cylinders, exact_below=margin) < margin


@tensor_cache(maxsize=8)
def _pair_tensors(device: str) -> tuple[torch.Tensor, torch.Tensor]:
    pairs = torch.as_tensor(sphere_model().self_pairs, device=device)
    return pairs[:, 0], pairs[:, 1]


def self_clearance(q: torch.Tensor) -> torch.Tensor:
    """Smallest gap between the self-collision sphere pairs per configuration: `(B,)`, m."""
    check_tensor("q", q, (None, DOF))
    centers = sphere_centers(q, "self")
    _, radii, _ = sphere_tensors(str(q.device), q.dtype, "self")
    i, j = _pair_tensors(str(q.device))
    gap = (centers.index_select(1, i) - centers.index_select(1, j)).norm(dim=-1) - radii[i] - radii[j]
    return gap.amin(dim=-1)


def self_collision(q: torch.Tensor) -> torch.Tensor:
    """`(B,)` bool: some self-collision sphere pair overlaps."""
    return self_clearance(q) < 0.0
