"""The checks every joint command to the arm passes, as pure functions of numbers (no robot, no clock).

- A target that is not 7 finite numbers, or lies outside the joint limits, is refused (`UnsafeCommandError`):
  the caller holds the arm. Nothing is silently clamped into range: a policy that asks for an impossible
  configuration is broken, not slightly off.
- A finite in-range target is limited per control tick: the step from the last command is at most
  `v_max · dt` per joint, and the step may change from the previous tick's by at most `a_max · dt²` (the
  velocity and acceleration limits, both scaled by `speed_fraction`). The limited target is what is sent and
  what `send_action` returns.
- Inputs older than the watchdog bound are refused (`StaleInputError`), and the caller holds the arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_avoid_everything.robot import constants as C


class UnsafeCommandError(RuntimeError):
    """A joint target was refused; the arm was held."""


class StaleInputError(RuntimeError):
    """A depth frame or a policy output was older than the watchdog bound; the arm was held."""


@dataclass(frozen=True)
class StepLimits:
    """Per-tick bounds at control period `dt` (s)."""

    dt: float
    speed_fraction: float = 0.5

    def __post_init__(self):
        if not self.dt > 0:
            raise ValueError(f"dt must be positive, got {self.dt}")
        if not 0 < self.speed_fraction <= 1:
            raise ValueError(f"speed_fraction must be in (0, 1], got {self.speed_fraction}")

    @property
    def max_step(self) -> np.ndarray:
        """Largest joint step per tick (rad), from the velocity limits."""
        return self.speed_fraction * C.VELOCITY_LIMITS * self.dt

    @property
    def max_step_change(self) -> np.ndarray:
        """Largest change of the joint step between consecutive ticks (rad), from the acceleration limits."""
        return self.speed_fraction * C.ACCELERATION_LIMITS * self.dt**2


def check_target(q_target: np.ndarray) -> np.ndarray:
    """`q_target` as float64 `(7,)` if finite and inside the joint limits; else `UnsafeCommandError`."""
    q = np.asarray(q_target, dtype=np.float64)
    if q.shape != (C.DOF,):
        raise UnsafeCommandError(f"joint target must have shape ({C.DOF},), got {q.shape}")
    bad = ~np.isfinite(q)
    if bad.any():
        raise UnsafeCommandError(
            f"joint target is not finite at {[C.JOINT_NAMES[i] for i in np.flatnonzero(bad)]}: {q}"
        )
    outside = (q < C.JOINT_LIMITS_LOWER) | (q > C.JOINT_LIMITS_UPPER)
    if outside.any():
        detail = ", ".join(
            f"{C.JOINT_NAMES[i]}={q[i]:.4f} not in [{C.JOINT_LIMITS_LOWER[i]:.4f}, {C.JOINT_LIMITS_UPPER[i]:.4f}]"
            for i in np.flatnonzero(outside)
        )
        raise UnsafeCommandError(f"joint target outside the joint limits: {detail}")
    return q


def limit_step(q_target: np.ndarray, q_last: np.ndarray, last_step: np.ndarray, limits: StepLimits) -> np.ndarray:
    """The target with its step from `q_last` clipped (per joint) into both per-tick bounds.

    `q_last` is the last commanded configuration and `last_step` the step that command made. The window is never
    empty (|last_step| ≤ max_step), so a fast-moving joint decelerates at the acceleration bound rather than
    stopping at once; where that would overshoot a joint limit, the limit wins.
    """
    step = np.asarray(q_target, dtype=np.float64) - q_last
    lo = np.maximum(-limits.max_step, last_step - limits.max_step_change)
    hi = np.minimum(limits.max_step, last_step + limits.max_step_change)
    return C.clamp_to_limits(q_last + np.clip(step, lo, hi))


class StepLimiter:
    """The per-tick limiter with its state: the last commanded configuration and the step that reached it."""

    def __init__(self, limits: StepLimits, q_start: np.ndarray):
        self.limits = limits
        self.reset(q_start)

    def reset(self, q: np.ndarray) -> None:
        """Restart from rest at `q` (after a hold, or a point-to-point move)."""
        self.q_cmd = np.asarray(q, dtype=np.float64).copy()
        self.last_step = np.zeros(C.DOF)

    def __call__(self, q_target: np.ndarray) -> np.ndarray:
        """`check_target` then `limit_step`: the configuration to send this tick."""
        q_send = limit_step(check_target(q_target), self.q_cmd, self.last_step, self.limits)
        self.last_step, self.q_cmd = q_send - self.q_cmd, q_send
        return q_send
