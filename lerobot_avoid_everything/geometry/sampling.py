"""Area-weighted surface sampling of a batch of scenes, on the scenes' device, from a seeded generator.

This is how the Mπformer's fully observed obstacle clouds are made (FACTS §2): every primitive gets points in
proportion to its surface area, uniformly over its surface. One vectorised pass for the whole batch, no Python
loop over scenes or primitives.
"""

from __future__ import annotations

import math

import torch

from lerobot_avoid_everything.geometry.scene import check_scene, cuboid_mask, cylinder_mask
from lerobot_avoid_everything.geometry.transforms import quaternion_to_matrix


def primitive_areas(cuboids: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
    """Surface areas `(B, K + M)` of every row (0 for padding), cuboids first."""
    s = cuboids[..., 7:10]
    box = 2.0 * (s[..., 0] * s[..., 1] + s[..., 1] * s[..., 2] + s[..., 2] * s[..., 0])
    r, h = cylinders[..., 7], cylinders[..., 8]
    cyl = 2.0 * math.pi * r * (r + h)
    return torch.cat([box * cuboid_mask(cuboids), cyl * cylinder_mask(cylinders)], dim=-1)


def sample_scene_surface(
    cuboids: torch.Tensor,
    cylinders: torch.Tensor,
    num_points: int,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """`num_points` surface samples of each scene: `(B, K, 10)`, `(B, M, 9)` -> `(B, num_points, 3)`.

    Raises ValueError if a scene has no primitives (there is nothing to sample).
    """
    check_scene(cuboids, cylinders)
    if num_points < 1:
        raise ValueError(f"`num_points` must be >= 1, got {num_points}")
    B, K = cuboids.shape[:2]
    device, dtype = cuboids.device, cuboids.dtype
    areas = primitive_areas(cuboids, cylinders)
    empty = areas.sum(dim=-1) <= 0
    if bool(empty.any()):
        raise ValueError(f"scene(s) {torch.nonzero(empty)[:, 0].tolist()} have no primitives to sample from")

    def uniform(*shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=generator, device=device, dtype=dtype)

    prim = torch.multinomial(areas, num_points, replacement=True, generator=generator)  # (B, N)
    # Rows side by side: cuboids (centre, quat, sx, sy, sz), cylinders (centre, quat, r, h, 0).
    params = torch.cat([cuboids, torch.nn.functional.pad(cylinders, (0, 1))], dim=1)  # (B, K + M, 10)
    p = params.gather(1, prim[..., None].expand(-1, -1, 10))  # (B, N, 10)
    is_box = prim < K
    u = uniform(B, num_points, 3)

    # Box: pick a face with probability proportional to its area, then a uniform point on it.
    half = 0.5 * p[..., 7:10]
    face_areas = torch.stack(
        [half[..., 1] * half[..., 2], half[..., 0] * half[..., 2], half[..., 0] * half[..., 1]], dim=-1
    )
    cdf = face_areas.cumsum(-1) / face_areas.sum(-1, keepdim=True).clamp_min(1e-30)
    axis = (uniform(B, num_points, 1) > cdf).sum(-1).clamp_max(2)  # normal axis of the face
    sign = torch.where(uniform(B, num_points) < 0.5, -1.0, 1.0).to(dtype)
    box_local = (2.0 * u - 1.0) * half
    normal_coord = (sign * half.gather(-1, axis[..., None])[..., 0])[..., None]
    box_local = torch.where(torch.nn.functional.one_hot(axis, 3).bool(), normal_coord, box_local)

    # Cylinder: cap or side by area, uniform on each.
    r, h = p[..., 7], p[..., 8]
    theta = 2.0 * math.pi * u[..., 1]
    side = u[..., 0] * (r + h) < h  # side area 2πrh vs caps 2πr²
    rho = torch.where(side, r, r * uniform(B, num_points).sqrt())
    z = torch.where(side, (u[..., 2] - 0.5) * h, sign * 0.5 * h)
    cyl_local = torch.stack([rho * theta.cos(), rho * theta.sin(), z], dim=-1)

    local = torch.where(is_box[..., None], box_local, cyl_local)
    R = quaternion_to_matrix(p[..., 3:7])  # (B, N, 3, 3)
    return (R @ local[..., None])[..., 0] + p[..., :3]
