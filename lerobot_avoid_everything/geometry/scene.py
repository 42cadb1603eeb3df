"""Boxes and cylinders, and scenes as padded batched tensors in the layout of the data contract.

`observation.scene.cuboids (K, 10)`: centre xyz, quaternion wxyz, full sizes xyz.
`observation.scene.cylinders (M, 9)`: centre xyz, quaternion wxyz, radius, height (along the local z axis).
A row of zeros is padding; a batch of scenes is `(B, K, 10)` and `(B, M, 9)`. Metres, base frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from lerobot_avoid_everything._validation import check_tensor

CUBOID_DIM = 10
CYLINDER_DIM = 9
_QUAT_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Cuboid:
    center: Sequence[float]
    size: Sequence[float]  # full extents along the local x, y, z
    quaternion_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0)

    def row(self) -> np.ndarray:
        row = np.array([*self.center, *self.quaternion_wxyz, *self.size], dtype=np.float64)
        if row.shape != (CUBOID_DIM,):
            raise ValueError(f"Cuboid needs a 3-d center, 3-d size and 4-d quaternion, got {self}")
        return row

    @property
    def surface_area(self) -> float:
        x, y, z = self.size
        return 2.0 * (x * y + y * z + z * x)


@dataclass(frozen=True)
class Cylinder:
    center: Sequence[float]
    radius: float
    height: float
    quaternion_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0)

    def row(self) -> np.ndarray:
        row = np.array([*self.center, *self.quaternion_wxyz, self.radius, self.height], dtype=np.float64)
        if row.shape != (CYLINDER_DIM,):
            raise ValueError(f"Cylinder needs a 3-d center and 4-d quaternion, got {self}")
        return row

    @property
    def surface_area(self) -> float:
        return 2.0 * np.pi * self.radius * (self.radius + self.height)


def pack_scene(
    cuboids: Sequence[Cuboid],
    cylinders: Sequence[Cylinder],
    max_cuboids: int | None = None,
    max_cylinders: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One scene as float32 arrays `(K, 10)`, `(M, 9)`, zero-padded to the given row counts."""
    k = len(cuboids) if max_cuboids is None else max_cuboids
    m = len(cylinders) if max_cylinders is None else max_cylinders
    if len(cuboids) > k:
        raise ValueError(f"scene has {len(cuboids)} cuboids but `max_cuboids` is {k}")
    if len(cylinders) > m:
        raise ValueError(f"scene has {len(cylinders)} cylinders but `max_cylinders` is {m}")
    cub = np.zeros((k, CUBOID_DIM), dtype=np.float32)
    cyl = np.zeros((m, CYLINDER_DIM), dtype=np.float32)
    for i, c in enumerate(cuboids):
        cub[i] = c.row()
    for i, c in enumerate(cylinders):
        cyl[i] = c.row()
    validate_scene_arrays(cub, cyl)
    return cub, cyl


def unpack_scene(cuboids: np.ndarray, cylinders: np.ndarray) -> tuple[list[Cuboid], list[Cylinder]]:
    """Inverse of `pack_scene` for one scene: the non-padding rows as primitives."""
    cuboids = np.asarray(cuboids, dtype=np.float64)
    cylinders = np.asarray(cylinders, dtype=np.float64)
    cubs = [Cuboid(tuple(r[:3]), tuple(r[7:10]), tuple(r[3:7])) for r in cuboids if np.any(r != 0)]
    cyls = [Cylinder(tuple(r[:3]), float(r[7]), float(r[8]), tuple(r[3:7])) for r in cylinders if np.any(r != 0)]
    return cubs, cyls


def cuboid_mask(cuboids: torch.Tensor) -> torch.Tensor:
    """`(..., K, 10)` -> `(..., K)` bool, True for real (non-padding) rows."""
    return (cuboids != 0).any(dim=-1)


def used_rows(rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """`rows (B, K, D)` with each scene's used rows first (their order kept) and only as many columns as the
    fullest scene uses: for reductions over a scene's primitives (a minimum distance, a first hit), which padding
    rows must not enter and which need not run over the columns where every scene but one is padding."""
    used = int(mask.sum(dim=1).max()) if mask.numel() else 0
    if used == rows.shape[1]:
        return rows
    order = torch.argsort((~mask).to(torch.int8), dim=1, stable=True)[:, :used]
    return rows.gather(1, order[..., None].expand(-1, -1, rows.shape[-1]))


def cylinder_mask(cylinders: torch.Tensor) -> torch.Tensor:
    """`(..., M, 9)` -> `(..., M)` bool, True for real (non-padding) rows."""
    return (cylinders != 0).any(dim=-1)


def _check_rows(name: str, rows: torch.Tensor, size_slice: slice, size_names: str) -> None:
    # One device-side reduction and a single host sync when everything is fine.
    real = (rows != 0).any(dim=-1)
    sizes = rows[..., size_slice]
    norms = rows[..., 3:7].norm(dim=-1)
    bad_size = real & ~(sizes > 0).all(dim=-1)
    bad_quat = real & ((norms - 1.0).abs() > _QUAT_TOLERANCE)
    finite = torch.isfinite(rows).all()
    if bool(finite) and not bool((bad_size | bad_quat).any()):
        return
    if not bool(finite):
        raise ValueError(f"`{name}` contains non-finite values (NaN or inf)")
    if bool(bad_size.any()):
        idx = tuple(int(i) for i in torch.nonzero(bad_size)[0])
        raise ValueError(
            f"`{name}` row {idx} is not padding (not all zeros) but has non-positive {size_names} {sizes[idx].tolist()}"
        )
    idx = tuple(int(i) for i in torch.nonzero(bad_quat)[0])
    raise ValueError(
        f"`{name}` row {idx} has a quaternion of norm {float(norms[idx]):.4f}; quaternions must be unit wxyz"
    )


def validate_scene_arrays(cuboids: np.ndarray | torch.Tensor, cylinders: np.ndarray | torch.Tensor) -> None:
    """Raise ValueError naming the row when a non-padding row has bad sizes or a non-unit quaternion."""
    cub = torch.as_tensor(cuboids)
    cyl = torch.as_tensor(cylinders)
    if cub.shape[-1:] != (CUBOID_DIM,):
        raise ValueError(f"`cuboids` must have shape (..., K, {CUBOID_DIM}), got {tuple(cub.shape)}")
    if cyl.shape[-1:] != (CYLINDER_DIM,):
        raise ValueError(f"`cylinders` must have shape (..., M, {CYLINDER_DIM}), got {tuple(cyl.shape)}")
    _check_rows("cuboids", cub, slice(7, 10), "sizes")
    _check_rows("cylinders", cyl, slice(7, 9), "radius/height")


def check_scene(cuboids: torch.Tensor, cylinders: torch.Tensor, batch: int | None = None) -> None:
    """Check a batch of scenes `(B, K, 10)`, `(B, M, 9)` (same batch size, dtype and device)."""
    check_tensor("cuboids", cuboids, (batch, None, CUBOID_DIM))
    check_tensor("cylinders", cylinders, (cuboids.shape[0], None, CYLINDER_DIM))
    if cuboids.dtype != cylinders.dtype or cuboids.device != cylinders.device:
        raise ValueError(
            f"`cuboids` ({cuboids.dtype}, {cuboids.device}) and `cylinders` ({cylinders.dtype}, {cylinders.device})"
            " must share dtype and device"
        )
    validate_scene_arrays(cuboids, cylinders)
