"""Exact signed distance from points to boxes, cylinders and whole scenes (batched, differentiable).

Negative inside, positive outside, metres. Padding rows never count (their distance is +inf), so a scene with
no primitives is infinitely far from everything. Gradients are finite everywhere, including on edges and at the
centre of a primitive (a safe norm replaces `sqrt(0)`).

On the CPU, `scene_sdf` runs one compiled pass over (point, primitive) that also forms the gradient with respect
to the points (the training loss's collision term, ROPE and the evaluation's checks need only that one); the
torch expression below it is the definition, used on other devices, when the scene itself needs a gradient,
and by the tests as the reference. Both have the same subgradients at ties (an even split, as `amax`/`amin`).
"""

from __future__ import annotations

import numpy as np
import torch

from lerobot_avoid_everything._validation import check_tensor
from lerobot_avoid_everything.geometry.scene import check_scene, cuboid_mask, cylinder_mask, used_rows
from lerobot_avoid_everything.geometry.transforms import quaternion_to_matrix

_TINY = 1e-20


def _safe_norm(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    return (x * x).sum(dim=dim).clamp_min(_TINY).sqrt()


def _to_local(points: torch.Tensor, centers: torch.Tensor, quats: torch.Tensor) -> torch.Tensor:
    """Points `(B, N, 3)` into each primitive's frame: `(B, N, P, 3)`.

    Local coordinates are `R^T (p - c) = [p, 1] @ [R; -c R]` for row vectors: stacking the P affine maps
    side by side makes it one `(N, 4) @ (4, 3P)` matmul per scene instead of B·P tiny ones.
    """
    B, N, _ = points.shape
    P = centers.shape[1]
    R = quaternion_to_matrix(quats)  # (B, P, 3, 3)
    affine = torch.cat([R, -(centers[:, :, None] @ R)], dim=2)  # (B, P, 4, 3)
    affine = affine.permute(0, 2, 1, 3).reshape(B, 4, 3 * P)
    homogeneous = torch.cat([points, torch.ones_like(points[..., :1])], dim=-1)
    return (homogeneous @ affine).view(B, N, P, 3)


def _box_like_sdf(q: torch.Tensor) -> torch.Tensor:
    # |max(q, 0)| + min(max_i q_i, 0); inside, the first term is the safe norm of zeros (1e-10 m).
    return _safe_norm(q.clamp_min(0.0)) + q.amax(dim=-1).clamp_max(0.0)


def cuboid_sdf(points: torch.Tensor, cuboids: torch.Tensor) -> torch.Tensor:
    """Signed distance of `points (B, N, 3)` to each cuboid `(B, K, 10)`: `(B, N, K)`; +inf on padding."""
    local = _to_local(points, cuboids[..., :3], cuboids[..., 3:7])
    d = _box_like_sdf(local.abs() - 0.5 * cuboids[:, None, :, 7:10])
    return d.masked_fill(~cuboid_mask(cuboids)[:, None, :], float("inf"))


def cylinder_sdf(points: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
    """Signed distance of `points (B, N, 3)` to each cylinder `(B, M, 9)`: `(B, N, M)`; +inf on padding."""
    local = _to_local(points, cylinders[..., :3], cylinders[..., 3:7])
    radial = _safe_norm(local[..., :2]) - cylinders[:, None, :, 7]
    axial = local[..., 2].abs() - 0.5 * cylinders[:, None, :, 8]
    d = _box_like_sdf(torch.stack([radial, axial], dim=-1))
    return d.masked_fill(~cylinder_mask(cylinders)[:, None, :], float("inf"))


def _check_points(points: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor) -> None:
    check_tensor("points", points, (None, None, 3))
    check_scene(cuboids, cylinders, batch=points.shape[0])
    if points.dtype != cuboids.dtype or points.device != cuboids.device:
        raise ValueError(
            f"`points` ({points.dtype}, {points.device}) must share dtype and device with the scene"
            f" ({cuboids.dtype}, {cuboids.device})"
        )


def scene_sdf(points: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
    """Signed distance of `points (B, N, 3)` to the union of a batch of scenes: `(B, N)`."""
    _check_points(points, cuboids, cylinders)
    # Padding is +inf and never the minimum: only the rows some scene of the batch uses are measured (datasets
    # pad every scene to the largest family's counts; a cubby uses ~9 of 40 cuboids and none of 16 cylinders).
    cuboids = used_rows(cuboids, cuboid_mask(cuboids))
    cylinders = used_rows(cylinders, cylinder_mask(cylinders))
    compiled = points.device.type == "cpu" and points.dtype in (torch.float32, torch.float64)
    if compiled and not (cuboids.requires_grad or cylinders.requires_grad):
        return _CompiledSceneSDF.apply(points, cuboids, cylinders)
    return _torch_scene_sdf(points, cuboids, cylinders)


def scene_sdf_reference(points: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
    """`scene_sdf` as torch expressions on any device, differentiable in the scene too."""
    _check_points(points, cuboids, cylinders)
    return _torch_scene_sdf(points, cuboids, cylinders)


def _torch_scene_sdf(points: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
    d = torch.full(points.shape[:2], float("inf"), dtype=points.dtype, device=points.device)
    if cuboids.shape[1]:
        d = torch.minimum(d, cuboid_sdf(points, cuboids).amin(dim=-1))
    if cylinders.shape[1]:
        d = torch.minimum(d, cylinder_sdf(points, cylinders).amin(dim=-1))
    return d


class _CompiledSceneSDF(torch.autograd.Function):
    """`scene_sdf` on the CPU: the kernel returns the distances and their gradient in the points, which the
    backward only scales (no graph of per-primitive tensors)."""

    @staticmethod
    def forward(ctx, points: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor) -> torch.Tensor:
        def frames(rows: torch.Tensor, used: torch.Tensor) -> tuple[np.ndarray, ...]:
            as_np = (rows[..., :3], quaternion_to_matrix(rows[..., 3:7]), rows[..., 7:], used)
            return tuple(t.detach().contiguous().numpy() for t in as_np)

        from lerobot_avoid_everything.geometry._sdf_compiled import scene_sdf_kernel  # numba: not at import

        pts = points.detach().contiguous().numpy()
        d, grad = scene_sdf_kernel(
            pts, *frames(cuboids, cuboid_mask(cuboids)), *frames(cylinders, cylinder_mask(cylinders))
        )
        d, grad = torch.from_numpy(d), torch.from_numpy(grad)
        ctx.save_for_backward(grad)
        return d

    @staticmethod
    def backward(ctx, grad_d: torch.Tensor):
        (grad,) = ctx.saved_tensors
        return grad * grad_d[..., None], None, None
