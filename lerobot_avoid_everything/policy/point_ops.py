"""Point-cloud operators of PointNet++ in plain PyTorch: farthest point sampling, ball query, grouping.

No compiled extension to build (the references' pointnet2_ops / torch-cluster are their users' most reported
install pain). On CUDA everything stays on the device; on the CPU exact farthest point sampling and the ball
query run in numba kernels over the whole batch (the FPS gives `fpsample`'s exact indices; the ball query stops
scanning once a ball is full, no `(M, N)` distance matrix), and deterministic FPS of large clouds goes through
`fpsample`'s QuickFPS. Batched: `(B, N, 3)` in, indices `(B, M)` out.
"""

from __future__ import annotations

import numba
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


# Below this many points the exact O(N·M) loop is already fast and QuickFPS's buckets would be nearly empty.
_QUICK_FPS_MIN_POINTS = 1024


def farthest_point_sample(points: torch.Tensor, num_samples: int, random_start: bool = False) -> torch.Tensor:
    """Indices `(B, num_samples)` of farthest point sampling of `points (B, N, 3)`.

    Deterministic (starting from point 0) unless `random_start`, which draws the first point from torch's RNG.
    On the CPU, deterministic calls on large clouds use fpsample's QuickFPS (bucketed kd-tree): about 10x
    faster than the exact loop, with the same coverage radius, though it picks its own start point and so a
    different (equally farthest-first) set.
    """
    B, N, _ = points.shape
    if num_samples > N:
        raise ValueError(f"`num_samples` ({num_samples}) exceeds the number of points ({N})")
    if random_start:
        start = torch.randint(0, N, (B,), device=points.device)
    else:
        start = torch.zeros(B, dtype=torch.long, device=points.device)
    if points.device.type == "cpu":
        import fpsample

        pts = points.detach().float().contiguous().numpy()
        if not random_start and N >= _QUICK_FPS_MIN_POINTS:
            out = [fpsample.bucket_fps_kdline_sampling(pts[b], num_samples, h=5, start_idx=0) for b in range(B)]
            return torch.from_numpy(np.stack(out).astype(np.int64))
        return torch.from_numpy(_fps_cpu(pts, num_samples, start.numpy()))
    return _fps_torch(points.detach(), num_samples, start)


@numba.njit(cache=True, nogil=True, parallel=True)
def _fps_cpu(points: np.ndarray, num_samples: int, start: np.ndarray) -> np.ndarray:
    """Exact farthest point sampling of each cloud of `points (B, N, 3)` float32 from `start (B,)`, the clouds in
    parallel: fpsample's `fps_sampling` index for index (float32 distances, ties to the last index), without a
    Python call per cloud."""
    B, N = points.shape[0], points.shape[1]
    out = np.empty((B, num_samples), dtype=np.int64)
    for b in numba.prange(B):
        dist = np.full(N, np.inf, dtype=np.float32)
        farthest = start[b]
        for i in range(num_samples):
            out[b, i] = farthest
            cx, cy, cz = points[b, farthest, 0], points[b, farthest, 1], points[b, farthest, 2]
            best, best_j = np.float32(-1.0), 0
            for j in range(N):
                dx, dy, dz = points[b, j, 0] - cx, points[b, j, 1] - cy, points[b, j, 2] - cz
                d = dx * dx + dy * dy + dz * dz
                if d < dist[j]:
                    dist[j] = d
                if dist[j] >= best:
                    best, best_j = dist[j], j
            farthest = best_j
    return out


def ball_query(
    points: torch.Tensor, centres: torch.Tensor, radius: float, max_neighbors: int, chunk: int = 512
) -> torch.Tensor:
    """Up to `max_neighbors` indices of points within `radius` of each centre: `(B, M, K)`.

    Like the reference CUDA op: the first neighbours in index order, short lists padded with the first
    neighbour (a centre drawn from the points is inside its own ball; an empty ball gives index 0).
    """
    if points.device.type == "cpu":
        pts = points.detach().float().contiguous().numpy()
        ctr = centres.detach().float().contiguous().numpy()
        return torch.from_numpy(_ball_query_cpu(pts, ctr, np.float32(radius * radius), max_neighbors))
    return _ball_query_torch(points.detach(), centres.detach(), radius, max_neighbors, chunk)


def _ball_query_torch(
    points: torch.Tensor, centres: torch.Tensor, radius: float, max_neighbors: int, chunk: int
) -> torch.Tensor:
    # Memory is O(B · chunk · N): the j-th neighbour is found by binary search in the running count of points
    # inside the ball, never by sorting.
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
        out.append(torch.where(idx < N, idx, 0))
    return torch.cat(out, dim=1)


@numba.njit(cache=True, nogil=True, parallel=True)
def _ball_query_cpu(points: np.ndarray, centres: np.ndarray, radius_sq: np.float32, k: int) -> np.ndarray:
    B, N = points.shape[0], points.shape[1]
    M = centres.shape[1]
    out = np.zeros((B, M, k), dtype=np.int64)
    for job in numba.prange(B * M):
        b, m = job // M, job % M
        cx, cy, cz = centres[b, m, 0], centres[b, m, 1], centres[b, m, 2]
        found = 0
        for n in range(N):
            dx, dy, dz = points[b, n, 0] - cx, points[b, n, 1] - cy, points[b, n, 2] - cz
            if dx * dx + dy * dy + dz * dz <= radius_sq:
                out[b, m, found] = n
                found += 1
                if found == k:
                    break
        for j in range(found, k):
            out[b, m, j] = out[b, m, 0]
    return out


def gather_points(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """`values (B, N, C)` at `idx (B, ...)` -> `(B, ..., C)`."""
    B, N, C = values.shape
    flat = idx.reshape(B, -1)
    out = values.gather(1, flat[..., None].expand(-1, -1, C))
    return out.reshape(*idx.shape, C)
