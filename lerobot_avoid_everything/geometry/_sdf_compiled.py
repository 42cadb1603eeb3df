"""The compiled CPU pass of `geometry.sdf.scene_sdf`: the distance of each point to the nearest used primitive of
its scene and the gradient of that distance with respect to the point, in one loop (kept apart so that importing
the geometry does not import numba)."""

from __future__ import annotations

import numba
import numpy as np

from lerobot_avoid_everything.geometry.sdf import _TINY


@numba.njit(cache=True, inline="always")
def _box_like(q0, q1, q2):
    """`_box_like_sdf` of `(q0, q1, q2)` and its gradient, with torch's subgradients: `clamp_min(0)` passes at
    0, the safe norm's is 0 below `_TINY`, and `amax` splits evenly among ties. A 2-vector is `q2 = -inf`."""
    a0, a1, a2 = max(q0, 0.0), max(q1, 0.0), max(q2, 0.0)
    s = a0 * a0 + a1 * a1 + a2 * a2
    norm = np.sqrt(max(s, _TINY))
    top = max(q0, q1, q2)
    ties = (q0 == top) + (q1 == top) + (q2 == top)
    share = 1.0 / ties if top <= 0.0 else 0.0
    inv = 1.0 / norm if s >= _TINY else 0.0
    g0 = a0 * inv + (share if q0 == top else 0.0)
    g1 = a1 * inv + (share if q1 == top else 0.0)
    g2 = a2 * inv + (share if q2 == top else 0.0)
    return norm + min(top, 0.0), g0, g1, g2


@numba.njit(cache=True, inline="always")
def _nearest(px, py, pz, centres, R, sizes, used, cylinder):
    """The smallest signed distance from `p` to the used primitives of one scene and its gradient (averaged
    over ties): `(d, dx, dy, dz)`; +inf and zero gradient when none is used."""
    best, ties = np.inf, 0
    gx = gy = gz = 0.0
    for k in range(centres.shape[0]):
        if not used[k]:
            continue
        ox, oy, oz = px - centres[k, 0], py - centres[k, 1], pz - centres[k, 2]
        l0 = ox * R[k, 0, 0] + oy * R[k, 1, 0] + oz * R[k, 2, 0]
        l1 = ox * R[k, 0, 1] + oy * R[k, 1, 1] + oz * R[k, 2, 1]
        l2 = ox * R[k, 0, 2] + oy * R[k, 1, 2] + oz * R[k, 2, 2]
        if cylinder:
            s = l0 * l0 + l1 * l1
            rho = np.sqrt(max(s, _TINY))
            d, g_radial, g_axial, _ = _box_like(rho - sizes[k, 0], abs(l2) - 0.5 * sizes[k, 1], -np.inf)
            g_rho = g_radial / rho if s >= _TINY else 0.0
            d0, d1, d2 = g_rho * l0, g_rho * l1, g_axial * np.sign(l2)
        else:
            d, g0, g1, g2 = _box_like(
                abs(l0) - 0.5 * sizes[k, 0], abs(l1) - 0.5 * sizes[k, 1], abs(l2) - 0.5 * sizes[k, 2]
            )
            d0, d1, d2 = g0 * np.sign(l0), g1 * np.sign(l1), g2 * np.sign(l2)
        if d > best:
            continue
        if d < best:
            best, ties = d, 0
            gx = gy = gz = 0.0
        ties += 1
        # d/dp = R d/dlocal
        gx += R[k, 0, 0] * d0 + R[k, 0, 1] * d1 + R[k, 0, 2] * d2
        gy += R[k, 1, 0] * d0 + R[k, 1, 1] * d1 + R[k, 1, 2] * d2
        gz += R[k, 2, 0] * d0 + R[k, 2, 1] * d1 + R[k, 2, 2] * d2
    if ties > 1:
        gx, gy, gz = gx / ties, gy / ties, gz / ties
    return best, gx, gy, gz


@numba.njit(cache=True, nogil=True, parallel=True)
def scene_sdf_kernel(points, cub_c, cub_R, cub_size, cub_used, cyl_c, cyl_R, cyl_size, cyl_used):
    B, N = points.shape[0], points.shape[1]
    d = np.empty((B, N), dtype=points.dtype)
    grad = np.empty((B, N, 3), dtype=points.dtype)
    for job in numba.prange(B * N):
        b, n = job // N, job % N
        px, py, pz = np.float64(points[b, n, 0]), np.float64(points[b, n, 1]), np.float64(points[b, n, 2])
        d_cub, cx, cy, cz = _nearest(px, py, pz, cub_c[b], cub_R[b], cub_size[b], cub_used[b], False)
        d_cyl, yx, yy, yz = _nearest(px, py, pz, cyl_c[b], cyl_R[b], cyl_size[b], cyl_used[b], True)
        # torch.minimum(cuboids, cylinders): an equal pair shares the gradient.
        w = 1.0 if d_cub < d_cyl else (0.0 if d_cub > d_cyl else 0.5)
        d[b, n] = min(d_cub, d_cyl)
        grad[b, n, 0] = w * cx + (1.0 - w) * yx
        grad[b, n, 1] = w * cy + (1.0 - w) * yy
        grad[b, n, 2] = w * cz + (1.0 - w) * yz
    return d, grad
