"""`tensor_cache`: memoise functions that build constant tensors (robot points, spheres, kinematic chains)."""

from __future__ import annotations

import functools

import torch


def tensor_cache(maxsize: int):
    """`functools.lru_cache` whose misses run outside inference mode: a first call under `torch.inference_mode()`
    (evaluation, the control loop) would otherwise cache inference tensors that later break autograd in training
    ("Inference tensors cannot be saved for backward")."""

    def decorate(fn):
        @functools.lru_cache(maxsize=maxsize)
        @functools.wraps(fn)
        def build(*args, **kwargs):
            with torch.inference_mode(False):
                return fn(*args, **kwargs)

        return build

    return decorate
