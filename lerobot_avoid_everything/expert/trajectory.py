"""Path post-processing for the expert: shortcutting and a time-parameterised, re-checked cubic spline."""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from lerobot_avoid_everything.robot import constants as C

# Which ends of a trajectory are at rest: (start, end). "cruise" samples the path at near-constant speed from
# the first step to the last (appendix B: "paths with similar velocities"); "cruise_stop" starts at speed and
# decelerates into the goal; "rest" starts and ends at rest.
TIMINGS = {"rest": (True, True), "cruise": (False, False), "cruise_stop": (False, True)}


def path_length(path: np.ndarray) -> float:
    """Joint-space length (sum of L2 segment lengths, rad)."""
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def _two_indices(rng: np.random.Generator, n: int) -> tuple[int, int]:
    """Two distinct indices of `range(n)`, ascending: the draws of `sorted(rng.choice(n, 2, replace=False))`
    (NumPy's Floyd sampling, then its one-draw shuffle of the pair), bit for bit, at a fifth of the cost."""
    a = int(rng.integers(n - 1))
    b = int(rng.integers(n))
    if b == a:
        b = n - 1
    rng.integers(2)  # the shuffle's draw: the order is sorted away, the stream must still advance
    return (a, b) if a < b else (b, a)


@numba.njit(cache=True)
def _shortcut_candidate(pts: np.ndarray, i: int, j: int, u_i: float, u_j: float):
    """The points `a` on segment i and `b` on segment j at fractions `u_i`, `u_j`, and whether the straight
    a -> b is shorter than the path between them (by more than 1e-9 rad, so that a straight run stays put)."""
    a = pts[i] + u_i * (pts[i + 1] - pts[i])
    b = pts[j] + u_j * (pts[j + 1] - pts[j])
    old = np.sqrt(np.sum((pts[i + 1] - a) ** 2)) + np.sqrt(np.sum((b - pts[j]) ** 2))
    for k in range(i + 1, j):
        old += np.sqrt(np.sum((pts[k + 1] - pts[k]) ** 2))
    return a, b, np.sqrt(np.sum((b - a) ** 2)) < old - 1e-9


@numba.njit(cache=True)
def _splice(pts: np.ndarray, n: int, i: int, j: int, a: np.ndarray, b: np.ndarray) -> int:
    """`pts[:n]` becomes `[*pts[:i + 1], a, b, *pts[j + 1:n]]` in place; returns its new length."""
    tail = pts[j + 1 : n].copy()
    pts[i + 1], pts[i + 2] = a, b
    pts[i + 3 : i + 3 + len(tail)] = tail
    return i + 3 + len(tail)


def shortcut(path: np.ndarray, checker, iterations: int, resolution: float, rng: np.random.Generator) -> np.ndarray:
    """Random shortcutting: join two states of the path when the straight segment between them is valid.

    Besides waypoints, the endpoints may be points part-way along segments, which lets corners be cut. The
    path lives in one array with room for every iteration (a shortcut adds at most one point), and the geometry
    of a try is compiled: the Python loop keeps only the random draws and the checker's `motion_valid`.
    """
    n = len(path)
    pts = np.empty((n + iterations, path.shape[1]))
    pts[:n] = path
    for _ in range(iterations):
        if n < 3:
            break
        i, j = _two_indices(rng, n - 1)
        a, b, shorter = _shortcut_candidate(pts, i, j, rng.random(), rng.random())
        if shorter and checker.motion_valid(a, b, resolution):
            n = _splice(pts, n, i, j, a, b)
    # Drop repeated states (zero-length segments break the spline's parameterisation).
    keep = np.ones(n, dtype=bool)
    last = pts[0]
    for k in range(1, n):
        keep[k] = np.linalg.norm(pts[k] - last) > 1e-6
        if keep[k]:
            last = pts[k]
    return pts[:n][keep]


@numba.njit(cache=True)
def _velocity_limit_curve(d1: np.ndarray, d2: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> np.ndarray:
    """The largest x = ṡ² per grid point that keeps every joint inside its velocity and acceleration limit."""
    grid, dof = d1.shape
    x = np.empty(grid)
    for i in range(grid):
        best = np.inf
        for j in range(dof):
            if d1[i, j] > 0.0:
                best = min(best, (vmax[j] / d1[i, j]) ** 2)
            if d2[i, j] > 0.0:
                best = min(best, amax[j] / d2[i, j])
        x[i] = best
    return x


@numba.njit(cache=True)
def _phase_plane(
    d1: np.ndarray,
    d2: np.ndarray,
    vmax: np.ndarray,
    amax: np.ndarray,
    ds: float,
    start_at_rest: bool,
    end_at_rest: bool,
) -> np.ndarray:
    """x = ṡ² on the grid: velocity limit curve, then backward and forward acceleration passes (into and from
    rest at the ends that ask for it, else from the velocity limit curve)."""
    grid, dof = d1.shape
    x = _velocity_limit_curve(d1, d2, vmax, amax)

    def max_accel(i: int, xi: float) -> float:
        best = np.inf
        for j in range(dof):
            if d1[i, j] > 0.0:
                best = min(best, (amax[j] - d2[i, j] * xi) / d1[i, j])
        return max(best, 0.0)

    if end_at_rest:
        x[grid - 1] = 0.0
    for i in range(grid - 2, -1, -1):  # backward: decelerate into the end at rest
        x[i] = min(x[i], x[i + 1] + 2.0 * ds * max_accel(i + 1, x[i + 1]))
    if start_at_rest:
        x[0] = 0.0
    for i in range(grid - 1):  # forward: accelerate from rest
        x[i + 1] = min(x[i + 1], x[i] + 2.0 * ds * max_accel(i, x[i]))
    return x


def time_profile(
    spline,
    length: float,
    velocity_limits: np.ndarray,
    acceleration_limits: np.ndarray,
    grid: int = 600,
    timing: str = "cruise_stop",
) -> tuple[np.ndarray, np.ndarray]:
    """Near time-optimal timing `t(s)` of a path `q(s)` within joint velocity and acceleration limits.

    Classic phase-plane passes on a grid of s with x = ṡ²: the velocity limit curve
    x ≤ min_j (v_j / |q'_j|)², a_j / |q''_j|; then a backward pass (able to stop at the end) and a forward pass
    (starting at rest), each end at rest or at speed as `timing` says (`TIMINGS`), with the conservative bound |s̈| ≤ min_j (a_j − |q''_j| x) / |q'_j|, since
    q̈_j = q'_j s̈ + q''_j ṡ². Returns the grid `s (G,)` and the times `t (G,)` to reach it.
    """
    s = np.linspace(0.0, length, grid)
    ds = s[1] - s[0]
    x = _phase_plane(
        np.abs(spline(s, 1)),
        np.abs(spline(s, 2)),
        velocity_limits.astype(np.float64),
        acceleration_limits.astype(np.float64),
        ds,
        *TIMINGS[timing],
    )
    v = np.sqrt(np.maximum(x, 0.0))
    dt = 2 * ds / np.maximum(v[:-1] + v[1:], 1e-12)
    return s, np.concatenate([[0.0], np.cumsum(dt)])


def time_parameterize(
    path: np.ndarray,
    dt: float,
    velocity_limits: np.ndarray,
    acceleration_limits: np.ndarray,
    checker,
    max_steps: int,
    resolution: float,
    attempts: int = 5,
    safety: float = 0.95,
    timing: str = "cruise_stop",
    valid: Callable[[np.ndarray], bool] | None = None,
) -> tuple[np.ndarray | None, str]:
    """A cubic spline through the path, timed near-optimally within the limits, sampled every `dt`.

    `timing` (`TIMINGS`) says which ends are at rest (zero derivative there; a free end has a natural end
    condition and starts at the speed limit): a policy's first step from a start at speed stands out of its
    input noise instead of creeping (benchmarks/RESULTS.md, "timing"). `time_profile` times it against `safety` × the limits (the margin
    absorbs the grid's discretisation). Every sample and every segment between samples is checked; where the
    spline leaves the free space, the path is densified so the spline hugs it more tightly, and fitting is
    retried; `valid(trajectory)`, where given, replaces the checker's test of every sample and segment. Returns
    `(trajectory (T, 7), "ok")` or `(None, reason)`.
    """
    from scipy.interpolate import CubicSpline

    waypoints = np.asarray(path, dtype=np.float64)
    if len(waypoints) < 2:
        return None, "path_too_short"
    for _ in range(attempts):
        # Centripetal parameterisation (square root of chord length): less overshoot at sharp corners.
        s = np.concatenate([[0.0], np.cumsum(np.sqrt(np.linalg.norm(np.diff(waypoints, axis=0), axis=1)))])
        if s[-1] < 1e-9:
            return waypoints[[0, -1]], "ok"
        start_rest, end_rest = TIMINGS[timing]
        bc = tuple(
            (1, np.zeros(waypoints.shape[1])) if rest else (2, np.zeros(waypoints.shape[1]))
            for rest in (start_rest, end_rest)
        )
        spline = CubicSpline(s, waypoints, bc_type=bc, axis=0)
        grid_s, grid_t = time_profile(
            spline, s[-1], safety * velocity_limits, safety * acceleration_limits, timing=timing
        )
        steps = math.ceil(grid_t[-1] / dt) + 1
        if steps > max_steps:
            return None, "too_long"
        # Stretch to a whole number of steps (slower, so still within the limits) and sample.
        t = np.arange(steps) * dt * grid_t[-1] / ((steps - 1) * dt)
        traj = spline(np.interp(t, grid_t, grid_s))
        traj[0], traj[-1] = waypoints[0], waypoints[-1]
        if not ((traj >= C.JOINT_LIMITS_LOWER) & (traj <= C.JOINT_LIMITS_UPPER)).all():
            waypoints = _densify(waypoints)
            continue
        if valid is not None:
            ok = valid(traj)
        else:
            ok = checker.valid_batch(traj).all() and all(
                checker.motion_valid(traj[k], traj[k + 1], resolution) for k in range(len(traj) - 1)
            )
        if ok:
            return traj, "ok"
        waypoints = _densify(waypoints)
    return None, "spline_in_collision"


def _densify(waypoints: np.ndarray) -> np.ndarray:
    mid = (waypoints[:-1] + waypoints[1:]) / 2
    out = np.empty((len(waypoints) + len(mid), waypoints.shape[1]))
    out[0::2], out[1::2] = waypoints, mid
    return out
