"""Argument checks shared by every public function: one place that words the errors users see.

A wrong shape, a non-floating dtype or a NaN raises `ValueError` naming the argument, its shape and what was
expected, so a user feeding the wrong key finds out at the call, not three layers down.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

# A shape spec is a tuple of ints (exact size), None (any size) and at most one leading Ellipsis (any number
# of leading dimensions, including none).
ShapeSpec = Sequence[int | None | type(Ellipsis)]


def _shape_matches(shape: tuple[int, ...], spec: ShapeSpec) -> bool:
    spec = tuple(spec)
    if spec and spec[0] is Ellipsis:
        tail = spec[1:]
        if len(shape) < len(tail):
            return False
        shape = shape[len(shape) - len(tail) :]
        spec = tail
    if len(shape) != len(spec):
        return False
    return all(s is None or s == d for d, s in zip(shape, spec, strict=True))


def _spec_str(spec: ShapeSpec) -> str:
    parts = ["..." if s is Ellipsis else ("*" if s is None else str(s)) for s in spec]
    return "(" + ", ".join(parts) + ")"


def check_tensor(
    name: str,
    x: object,
    shape: ShapeSpec,
    *,
    floating: bool = True,
    finite: bool = True,
) -> torch.Tensor:
    """Check a torch tensor argument and return it; raise ValueError naming `name` when it is wrong."""
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"`{name}` must be a torch.Tensor of shape {_spec_str(shape)}, got {type(x).__name__}")
    if floating and not x.is_floating_point():
        raise ValueError(f"`{name}` must be a floating-point tensor (float32 or float64), got dtype {x.dtype}")
    if not _shape_matches(tuple(x.shape), shape):
        raise ValueError(f"`{name}` must have shape {_spec_str(shape)}, got {tuple(x.shape)}")
    if finite and floating and x.numel() and not bool(torch.isfinite(x).all()):
        bad = int((~torch.isfinite(x)).sum())
        raise ValueError(f"`{name}` contains {bad} non-finite value(s) (NaN or inf)")
    return x


def check_array(name: str, x: object, shape: ShapeSpec, *, finite: bool = True) -> np.ndarray:
    """NumPy twin of `check_tensor` for the planner-side functions; returns a contiguous float64 array."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        arr = np.asarray(x)
    except Exception as exc:  # noqa: BLE001 - anything unconvertible is the caller's error
        raise ValueError(f"`{name}` must be array-like of shape {_spec_str(shape)}: {exc}") from exc
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"`{name}` must be a real numeric array, got dtype {arr.dtype}")
    if not _shape_matches(arr.shape, shape):
        raise ValueError(f"`{name}` must have shape {_spec_str(shape)}, got {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if finite and arr.size and not np.isfinite(arr).all():
        raise ValueError(f"`{name}` contains {int((~np.isfinite(arr)).sum())} non-finite value(s) (NaN or inf)")
    return arr
