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

# A face whose outward normal points down (n_z below this) and whose centre lies at or under the ground
# (z <= GROUND_Z) rests on the floor or is the floor's underside: no camera sees it and it bounds no free space
# the arm can reach, so it gets no points (it would take half the floor's share of the cloud).
_DOWN_NORMAL_Z = -0.5
GROUND_Z = 1e-3  # m


def box_face_areas(cuboids: torch.Tensor) -> torch.Tensor:
    """Visible areas `(..., 6)` of the faces -x, +x, -y, +y, -z, +z of each cuboid row: zero for faces that
    face down at or below the ground (see `_DOWN_NORMAL_Z`) and for padding rows."""
    s = cuboids[..., 7:10]
    per_axis = torch.stack([s[..., 1] * s[..., 2], s[..., 0] * s[..., 2], s[..., 0] * s[..., 1]], dim=-1)
    areas = per_axis.repeat_interleave(2, dim=-1)
    R = quaternion_to_matrix(cuboids[..., 3:7])  # (..., 3, 3): columns are the local axes in the base frame
    signs = torch.tensor([-1.0, 1.0], dtype=cuboids.dtype, device=cuboids.device).repeat(3)
    normal_z = R[..., 2, :].repeat_interleave(2, dim=-1) * signs  # z of each face's outward normal
    centre_z = cuboids[..., 2:3] + normal_z * (0.5 * s).repeat_interleave(2, dim=-1)
    hidden = (normal_z < _DOWN_NORMAL_Z) & (centre_z <= GROUND_Z)
    return torch.where(hidden, torch.zeros_like(areas), areas) * cuboid_mask(cuboids)[..., None]


def primitive_areas(cuboids: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
    """Sampled surface areas `(B, K + M)` of every row (0 for padding), cuboids first: boxes count only their
    visible faces (`box_face_areas`)."""
    box = box_face_areas(cuboids).sum(-1)
    r, h = cylinders[..., 7], cylinders[..., 8]
    cyl = 2.0 * math.pi * r * (r + h)
    return torch.cat([box, cyl * cylinder_mask(cylinders)], dim=-1)


def sample_scene_surface(
    cuboids: torch.Tensor,
    cylinders: torch.Tensor,
    num_points: int,
    generator: torch.Generator | None = None,
    batch_invariant: bool = False,
) -> torch.Tensor:
    """`num_points` surface samples of each scene: `(B, K, 10)`, `(B, M, 9)` -> `(B, num_points, 3)`.

    With `batch_invariant`, every row uses the same uniform draws (inverse-CDF sampling of the primitive and the
    face), so a scene's samples depend only on the scene and the generator's state, not on the other rows: the
    policy's deterministic mode gives a problem the same cloud alone or in any batch, and N processes of batch B/N
    see the clouds one process of batch B sees.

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
        if batch_invariant:
            return torch.rand(1, *shape[1:], generator=generator, device=device, dtype=dtype).expand(*shape)
        return torch.rand(*shape, generator=generator, device=device, dtype=dtype)

    def categorical(weights: torch.Tensor, n: int) -> torch.Tensor:
        """(rows, n) indices drawn with probability proportional to `weights (rows, P)`."""
        if not batch_invariant:
            return torch.multinomial(weights, n, replacement=True, generator=generator)
        cdf = weights.cumsum(-1)
        cdf = (cdf / cdf[..., -1:]).contiguous()
        u = uniform(B, n * (weights.shape[0] // B)).reshape(weights.shape[0], n).to(cdf.dtype)
        return torch.searchsorted(cdf, u.contiguous(), right=True).clamp_max(weights.shape[-1] - 1)

    prim = categorical(areas, num_points)  # (B, N)
    # Rows side by side: cuboids (centre, quat, sx, sy, sz), cylinders (centre, quat, r, h, 0).
    params = torch.cat([cuboids, torch.nn.functional.pad(cylinders, (0, 1))], dim=1)  # (B, K + M, 10)
    p = params.gather(1, prim[..., None].expand(-1, -1, 10))  # (B, N, 10)
    is_box = prim < K
    u = uniform(B, num_points, 3)

    # Box: pick one of the six faces with probability proportional to its visible area, then a uniform point.
    half = 0.5 * p[..., 7:10]
    # Face areas once per primitive row (unused for cylinder rows), gathered per point.
    faces = box_face_areas(params)  # (B, K + M, 6): -x, +x, -y, +y, -z, +z
    face_areas = faces.gather(1, prim[..., None].expand(-1, -1, 6)).flatten(0, 1)  # (B N, 6)
    face = categorical(face_areas.clamp_min(1e-30), 1).view(B, num_points)
    axis, sign = face // 2, (2 * (face % 2) - 1).to(dtype)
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
