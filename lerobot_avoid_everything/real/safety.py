"""The checks every joint command to the arm passes, as pure functions of numbers (no robot, no clock).

- A target that is not 7 finite real numbers (a bool, a numeric string or a complex number is refused, not
  converted), or lies outside the joint limits, is refused (`UnsafeCommandError`):
  the caller holds the arm. Nothing is silently clamped into range: a policy that asks for an impossible
  configuration is broken, not slightly off.
- A finite in-range target is limited by the real time since the last command (a monotonic clock, at most one
  control period `dt`): the joint velocity it implies is at most `v_max` and changes by at most `a_max` times
  that time (the velocity and acceleration limits, both scaled by `speed_fraction`). A burst of calls therefore
  moves the arm no faster than one call per tick would. The limited target is what is sent and what
  `send_action` returns; it is checked again (finite, in the limits, within the bound) right before it goes.
- Joint readings the limiter restarts from (at connect, after a hold) must be finite and inside the limits
  (`READING_TOLERANCE`); a bad reading refuses every command until a good one (`UnsafeCommandError`).
- Inputs older than the watchdog bound are refused (`StaleInputError`), and the caller holds the arm.
"""

from __future__ import annotations

import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lerobot_avoid_everything.robot import constants as C

READING_TOLERANCE = 0.01  # rad a joint reading may lie past a limit (encoder noise at the stops)
# rad a target may lie past a limit and be clamped onto it: float32 rounding of the limit itself (a policy at a
# limit returns float32(-0.0698) = -0.06979999..., past joint 4's upper limit by 3e-9 rad).
TARGET_TOLERANCE = 1e-6
# The longest control period the limiter is derived for: a larger dt (or inf) would let one command after a pause
# move a joint by a velocity limit times that pause.
MAX_DT_S = 1.0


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
        if not (isinstance(self.dt, numbers.Real) and 0 < self.dt <= MAX_DT_S):
            raise ValueError(f"dt must be in (0, {MAX_DT_S}] s, got {self.dt!r}")
        if not 0 < self.speed_fraction <= 1:
            raise ValueError(f"speed_fraction must be in (0, 1], got {self.speed_fraction}")

    @property
    def max_velocity(self) -> np.ndarray:
        return self.speed_fraction * C.VELOCITY_LIMITS

    @property
    def max_acceleration(self) -> np.ndarray:
        return self.speed_fraction * C.ACCELERATION_LIMITS

    @property
    def max_step(self) -> np.ndarray:
        """Largest joint step per tick (rad), from the velocity limits."""
        return self.max_velocity * self.dt

    @property
    def max_step_change(self) -> np.ndarray:
        """Largest change of the joint step between consecutive ticks (rad), from the acceleration limits."""
        return self.max_acceleration * self.dt**2


def is_real_number(value) -> bool:
    """A real number (int or float of Python, numpy or a one-element tensor), not a bool, string or complex."""
    if isinstance(value, bool | np.bool_):
        return False
    if isinstance(value, numbers.Real):
        return True
    kind = getattr(getattr(value, "dtype", None), "kind", None)
    if kind is None and hasattr(value, "dtype"):  # a torch tensor: its dtype has no `kind`
        value = np.asarray(value)
        kind = value.dtype.kind
    return kind in ("i", "u", "f") and np.size(value) == 1


def real_joint_array(q_in, what: str) -> np.ndarray:
    """`q_in` as float64 if it is real numbers: an array of integer or float dtype, or a sequence of real
    numbers; `UnsafeCommandError` otherwise (numpy would turn True into 1.0, "0.5" into 0.5 and drop an
    imaginary part)."""
    shown = " ".join(repr(q_in).split())
    if isinstance(q_in, list | tuple):
        bad = [v for v in q_in if not is_real_number(v)]
        if bad:
            raise UnsafeCommandError(f"joint {what} must be real numbers, got {bad[0]!r} in {shown}")
    try:
        arr = np.asarray(q_in)
    except (TypeError, ValueError) as e:
        raise UnsafeCommandError(f"joint {what} is not numbers: {shown}") from e
    if arr.dtype.kind == "O":
        if not all(is_real_number(v) for v in arr.reshape(-1)):
            raise UnsafeCommandError(f"joint {what} must be real numbers, got {shown}")
    elif arr.dtype.kind not in ("i", "u", "f"):
        raise UnsafeCommandError(f"joint {what} must be real numbers, got {arr.dtype} values {shown}")
    try:
        return arr.astype(np.float64)
    except (TypeError, ValueError) as e:
        raise UnsafeCommandError(f"joint {what} is not numbers: {shown}") from e


def _checked_joints(q_in, what: str, tolerance: float = 0.0) -> np.ndarray:
    """`q_in` as float64 `(7,)` if real numbers, finite and within `tolerance` of the joint limits; else
    `UnsafeCommandError` naming the joints (`what`: "target" or "reading")."""
    q = real_joint_array(q_in, what)
    if q.shape != (C.DOF,):
        raise UnsafeCommandError(f"joint {what} must have shape ({C.DOF},), got {q.shape}")
    bad = ~np.isfinite(q)
    if bad.any():
        names = ", ".join(f"{C.JOINT_NAMES[i]}={q[i]}" for i in np.flatnonzero(bad))
        raise UnsafeCommandError(f"joint {what} is not finite: {names}")
    outside = (q < C.JOINT_LIMITS_LOWER - tolerance) | (q > C.JOINT_LIMITS_UPPER + tolerance)
    if outside.any():
        detail = ", ".join(
            f"{C.JOINT_NAMES[i]}={q[i]:.4f} not in [{C.JOINT_LIMITS_LOWER[i]:.4f}, {C.JOINT_LIMITS_UPPER[i]:.4f}]"
            for i in np.flatnonzero(outside)
        )
        raise UnsafeCommandError(f"joint {what} outside the joint limits: {detail}")
    return q


def check_target(q_target: np.ndarray) -> np.ndarray:
    """`q_target` as float64 `(7,)` if finite and inside the joint limits (within `TARGET_TOLERANCE`, clamped
    onto them); else `UnsafeCommandError`."""
    return C.clamp_to_limits(_checked_joints(q_target, "target", TARGET_TOLERANCE))


def check_reading(q_reading: np.ndarray) -> np.ndarray:
    """The arm's joint reading as float64 `(7,)`, clamped into the limits when it lies within
    `READING_TOLERANCE` of them; `UnsafeCommandError` naming the joints when it is not finite or further out."""
    return C.clamp_to_limits(_checked_joints(q_reading, "reading", READING_TOLERANCE))


def limit_step(
    q_target: np.ndarray,
    q_last: np.ndarray,
    last_velocity: np.ndarray,
    limits: StepLimits,
    elapsed: float | None = None,
) -> np.ndarray:
    """The target with its step from `q_last` bounded so that the velocity over `elapsed` seconds (default: one
    tick, `limits.dt`) is at most `max_velocity` and differs from `last_velocity` by at most
    `max_acceleration · elapsed`.

    The step is scaled as a whole where the bounds allow it, so the command stays on the straight joint-space
    motion toward the target that the run-time guard (`collision.guard`) checked; where no scaling satisfies
    them (a fast-moving joint that must decelerate, not stop), each joint is clipped to its own window. The
    window is never empty (|last_velocity| ≤ max_velocity), so a fast-moving joint decelerates at the
    acceleration bound rather than stopping at once; where that would overshoot a joint limit, the limit wins.
    """
    e = limits.dt if elapsed is None else min(max(float(elapsed), 0.0), limits.dt)
    step = np.asarray(q_target, dtype=np.float64) - q_last
    lo = np.maximum(-limits.max_velocity, last_velocity - limits.max_acceleration * e) * e
    hi = np.minimum(limits.max_velocity, last_velocity + limits.max_acceleration * e) * e
    scale = _largest_scale(step, lo, hi)
    limited = scale * step if scale is not None else np.clip(step, lo, hi)
    return C.clamp_to_limits(q_last + limited)


def _largest_scale(step: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float | None:
    """The largest s in [0, 1] with lo <= s · step <= hi on every joint, or None if there is none."""
    s_lo, s_hi = 0.0, 1.0
    for d, a, b in zip(step, lo, hi, strict=True):
        if abs(d) < 1e-15:
            if not a <= 0.0 <= b:
                return None
            continue
        first, second = sorted((a / d, b / d))
        s_lo, s_hi = max(s_lo, first), min(s_hi, second)
    return s_hi if s_lo <= s_hi else None


class StepLimiter:
    """The limiter with its state: the last commanded configuration, the velocity that reached it and when.

    `clock` is a monotonic clock in seconds (`time.monotonic`); the motion a command may make is bounded by the
    time since the previous command, whatever the rate of calls."""

    def __init__(
        self, limits: StepLimits, q_start: np.ndarray | None = None, clock: Callable[[], float] = time.monotonic
    ):
        self.limits, self.clock = limits, clock
        self.q_cmd, self.velocity, self.t_cmd = None, np.zeros(C.DOF), clock()
        if q_start is not None:
            self.reset(q_start)

    def reset(self, q_reading: np.ndarray) -> None:
        """Restart from rest at the arm's reading (after a hold, or a point-to-point move); a bad reading leaves
        the limiter refusing every command until a good one."""
        self.q_cmd = None
        self.q_cmd = check_reading(q_reading)
        self.velocity = np.zeros(C.DOF)
        self.t_cmd = self.clock()

    def __call__(self, q_target: np.ndarray) -> np.ndarray:
        """`check_target`, `limit_step` over the time since the last command, then a last check of what will
        be sent: the configuration to send now."""
        now = self.clock()
        q_send, elapsed = self._plan(q_target, now)
        step = q_send - self.q_cmd
        self.velocity = step / elapsed if elapsed > 0 else self.velocity
        self.q_cmd, self.t_cmd = q_send, now
        return q_send

    def preview(self, q_target: np.ndarray) -> np.ndarray:
        """What a call now would send, with nothing changed: the configuration a run-time check must judge, since
        the limiter moves it from the last command, not from where the arm is."""
        return self._plan(q_target, self.clock())[0]

    def _plan(self, q_target: np.ndarray, now: float) -> tuple[np.ndarray, float]:
        target = check_target(q_target)
        if self.q_cmd is None:
            raise UnsafeCommandError("no valid joint reading since the last hold: refusing every command")
        elapsed = min(max(now - self.t_cmd, 0.0), self.limits.dt)
        q_send = check_target(limit_step(target, self.q_cmd, self.velocity, self.limits, elapsed))
        step = q_send - self.q_cmd
        if (np.abs(step) > self.limits.max_velocity * elapsed + 1e-9).any():
            raise UnsafeCommandError(f"internal: a step of {step} in {elapsed:.4f} s exceeds the velocity bound")
        return q_send, elapsed
