"""Point-cloud operators of PointNet++ in plain PyTorch: farthest point sampling, ball query, grouping.

No compiled extension (the references' pointnet2_ops / torch-cluster are their users' most reported install
pain). On CUDA everything stays on the device; on the CPU farthest point sampling runs through `fpsample`
(C++, 5–30x faster than a torch loop) when it is installed. Batched: `(B, N, 3)` in, indices `(B, M)` out.
"""

from __future__ import annotations

import numpy as np
import torch


def _fps_torch(points: torch.Tensor, num_samples: int, start: torch.Tensor) -> torch.Tensor:
    B, N, _ = points.shape
    idx = torch.empty(B, num_samples, dtype=torch.long, device=points.device)
    dist = torch.full((B, N), float("inf"), dtype=points.dtype, device=points.device)
    farthest = start
    batch = torch.arange(B, device=points.device)
    for i in range(num_samples):
        idx[:, i] = farthest
        centre = points[batch, farthest][:, None]  # (B, 1, 3)
        dist = torch.minimum(dist, ((points - centre) ** 2).sum(-1))
        farthest = dist.argmax(dim=-1)
    return idx


def farthest_point_sample(points: torch.Tensor, num_samples: int, random_start: bool = False) -> torch.Tensor:
    """Indices `(B, num_samples)` of farthest point sampling of `points (B, N, 3)`.

    Deterministic (starting from point 0) unless `random_start`, which draws the first point from torch's RNG.
    """
    B, N, _ = points.shape
    if num_samples > N:
        raise ValueError(f"`num_samples` ({num_samples}) exceeds the number of points ({N})")
    if random_start:
        start = torch.randint(0, N, (B,), device=points.device)
    else:
        start = torch.zeros(B, dtype=torch.long, device=points.device)
    if points.device.type == "cpu":
        try:
            import fpsample
        except ImportError:
            fpsample = None
        if fpsample is not None:
            pts = points.detach().float().numpy()
            # Exact FPS: the bucket / kd-line variants are faster but pick other points and ignore the start.
            out = [fpsample.fps_sampling(pts[b], num_samples, start_idx=int(start[b])) for b in range(B)]
            return torch.from_numpy(np.stack(out).astype(np.int64))
    return _fps_torch(points.detach(), num_samples, start)


def ball_query(
    points: torch.Tensor, centres: torch.Tensor, radius: float, max_neighbors: int, chunk: int = 512
) -> torch.Tensor:
    """Up to `max_neighbors` indices of points within `radius` of each centre: `(B, M, K)`.

    Like the reference CUDA op: the first neighbours in index order, short lists padded with the first
    neighbour (a centre drawn from the points is inside its own ball). Memory is O(B · chunk · N): the j-th
    neighbour is found by binary search in the running count of points inside the ball, never by sorting.
    """
    B, N, _ = points.shape
    want = torch.arange(1, max_neighbors + 1, device=points.device, dtype=torch.int32)
    out = []
    for c in range(0, centres.shape[1], chunk):
        ctr = centres[:, c : c + chunk]
        inside = torch.cdist(ctr, points) <= radius  # (B, m, N)
        count = inside.cumsum(dim=-1, dtype=torch.int32)
        idx = torch.searchsorted(count, want.expand(B, ctr.shape[1], -1).contiguous())  # (B, m, K), N if absent
        first = idx[..., :1]
        idx = torch.where(idx < N, idx, first)
        out.append(idx.clamp_max(N - 1))  # an empty ball (centre not from the points) falls back to the last point
    return torch.cat(out, dim=1)


def gather_points(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """`values (B, N, C)` at `idx (B, ...)` -> `(B, ..., C)`."""
    B, N, C = values.shape
    flat = idx.reshape(B, -1)
    out = values.gather(1, flat[..., None].expand(-1, -1, C))
    return out.reshape(*idx.shape, C)
