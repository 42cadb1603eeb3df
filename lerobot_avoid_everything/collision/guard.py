"""The run-time guard: never command the arm into what it observes.

`guard(q, action, obstacles)` takes the current configuration, the policy's next one and what the policy
observes, and returns a configuration that is clear, or the current one with a reason. "Clear" is the
project's one collision model: every scene-set sphere of the scene-checked links at least `margin` from the
observed obstacles, no self-collision pair of the self set overlapping, inside the joint limits, and the
straight joint-space motion from the current configuration collision-free at the expert's edge resolution
(`expert.planner.ExpertConfig.edge_resolution`, 0.01 rad), so a step cannot pass through a thin board.

The observation is all it reads (`ObservedObstacles`): the scene's primitives where the batch has them (exact
signed distance), or the obstacle cloud of a depth camera (the distance to the nearest cloud point, from a
grid of the points built once per frame); never the true scene behind a camera. Geometry the camera does not
show is unknown to it: the guard stops the arm short of what is seen, the network's priors must do the rest.

A clear action comes back unchanged. Otherwise the guard projects it: the configuration nearest the action
that satisfies the clearances of its end state and of the states along its motion, linearised through the
spheres' Jacobians around the action and then around each iterate (a least-distance problem, solved by NNLS),
so the command slides along what it pressed into instead of stopping, no joint moving more than twice as far
as in the network's own step; failing that, a shorter step toward it; failing that, it holds. (A step toward
the goal configuration where the network's step was blocked was measured and bought nothing:
benchmarks/RESULTS.md, "guard_design".)

Numba kernels beside the planner's checker (`collision.fast`): the same kinematics, sphere sets and
primitive SDFs, here returning clearances and their gradients in joint space instead of a verdict.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from lerobot_avoid_everything._validation import check_array
from lerobot_avoid_everything.collision.fast import (
    _apply,
    _box_sdf,
    _cylinder_sdf,
    _fk,
    _inline,
    _jit,
    _RobotArrays,
    pack_primitives,
)
from lerobot_avoid_everything.robot.constants import DOF, JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER

# Clearance the guard keeps (m). Primitives are exact: 3 mm, under the 5 mm the goal rule and the expert keep,
# so the arm can still reach its goal. A cloud samples the surfaces (4,096 points, ~1-2 cm apart on a cubby):
# a sphere can lie nearer a surface than to its nearest point, so the margin covers the spacing; 1 cm also
# makes "a collision with seen geometry" (a colliding sphere within 1 cm of a cloud point) impossible.
SCENE_MARGIN_M = 0.003
CLOUD_MARGIN_M = 0.010
EDGE_RESOLUTION_RAD = 0.01  # the expert's edge resolution (expert.planner.ExpertConfig.edge_resolution)
PROJECTION_OVERSHOOT_M = 0.001  # the projection aims this far past the margin: linearisation lands short
PROJECTION_ITERATIONS = 8
# How far the projection may move a joint, in units of the action's largest joint move: at 1 the dresser's
# neutral-goal problems lost a tenth of their successes (sliding along a drawer needs more than the step that
# pressed into it); at 2 no family lost against unbounded iterates (benchmarks/RESULTS.md, "guard_design").
PROJECTION_STEP_FACTOR = 2.0
SELF_TARGET_M = 0.002  # the projection's target gap for self-collision pairs
_TERM_REACH_M = 0.03  # rows within this of the target are linearised too (they become active after a step)
_CLOUD_CELL_M = 0.05
_CHORD_SPACING_RAD = 0.02  # states of the motion the projection keeps clear (the final check is at the resolution)

CLEAR, PROJECTED, SHORTENED, HELD = "clear", "projected", "shortened", "held"
STATUSES = (CLEAR, PROJECTED, SHORTENED, HELD)


# -- kernels -------------------------------------------------------------------------------------------------
@_inline
def _prims_distance(prims, kind, cand, n_cand, x, y, z):
    d = math.inf
    for k in range(n_cand):
        i = cand[k]
        d = min(d, _box_sdf(prims, i, x, y, z) if kind[i] == 0 else _cylinder_sdf(prims, i, x, y, z))
    return d


@_inline
def _cloud_nearest(points, cloud_grid, cloud_dims, cell_start, x, y, z, reach, first, out):
    """Distance from (x, y, z) to the nearest cloud point within `reach` (inf if none); its xyz in `out`. With
    `first`, the first point found within `reach` (a bound test needs no more)."""
    h = cloud_grid[3]
    x0 = max(0, int(math.floor((x - reach - cloud_grid[0]) / h)))
    x1 = min(cloud_dims[0] - 1, int(math.floor((x + reach - cloud_grid[0]) / h)))
    y0 = max(0, int(math.floor((y - reach - cloud_grid[1]) / h)))
    y1 = min(cloud_dims[1] - 1, int(math.floor((y + reach - cloud_grid[1]) / h)))
    z0 = max(0, int(math.floor((z - reach - cloud_grid[2]) / h)))
    z1 = min(cloud_dims[2] - 1, int(math.floor((z + reach - cloud_grid[2]) / h)))
    if x0 > x1 or y0 > y1 or z0 > z1:
        return math.inf
    best = reach * reach
    found = False
    for ix in range(x0, x1 + 1):
        for iy in range(y0, y1 + 1):
            base = (ix * cloud_dims[1] + iy) * cloud_dims[2]
            for k in range(cell_start[base + z0], cell_start[base + z1 + 1]):
                d2 = (x - points[k, 0]) ** 2 + (y - points[k, 1]) ** 2 + (z - points[k, 2]) ** 2
                if d2 <= best:
                    best = d2
                    found = True
                    out[0] = points[k, 0]
                    out[1] = points[k, 1]
                    out[2] = points[k, 2]
                    if first:
                        return math.sqrt(best)
    return math.sqrt(best) if found else math.inf


@_inline
def _jacobian_row(T, joint_frame, affects, f, px, py, pz, nx, ny, nz, row):
    """row[j] = n · d p / d q_j for a point p moving with frame f (revolute joints about their frame's z)."""
    for j in range(joint_frame.shape[0]):
        if not affects[f, j]:
            row[j] = 0.0
            continue
        g = joint_frame[j]
        ax, ay, az = T[g, 0, 2], T[g, 1, 2], T[g, 2, 2]
        rx, ry, rz = px - T[g, 0, 3], py - T[g, 1, 3], pz - T[g, 2, 3]
        row[j] = nx * (ay * rz - az * ry) + ny * (az * rx - ax * rz) + nz * (ax * ry - ay * rx)


@_inline
def _distance(obs, cand, n_cand, x, y, z, reach, bound, near):
    """Distance from (x, y, z) to the observed obstacles, exact below `reach` (above it, anything > `reach`); for
    a `bound` test of a cloud, any distance below `reach` (the first point found)."""
    cloud_mode, prims, kind, points, cloud_grid, cloud_dims, cell_start = obs
    if cloud_mode:
        return _cloud_nearest(points, cloud_grid, cloud_dims, cell_start, x, y, z, reach, bound, near)
    return _prims_distance(prims, kind, cand, n_cand, x, y, z)


@_inline
def _normal(cloud_mode, prims, kind, cand, n_cand, x, y, z, d, near):
    """Unit direction in which the distance grows at (x, y, z): away from the nearest cloud point, or the
    primitives' SDF gradient by central differences (exact away from edges, a subgradient at them)."""
    if cloud_mode:
        nx, ny, nz = x - near[0], y - near[1], z - near[2]
        norm = max(d, 1e-12)
    else:
        h = 1e-6
        nx = _prims_distance(prims, kind, cand, n_cand, x + h, y, z) - _prims_distance(
            prims, kind, cand, n_cand, x - h, y, z
        )
        ny = _prims_distance(prims, kind, cand, n_cand, x, y + h, z) - _prims_distance(
            prims, kind, cand, n_cand, x, y - h, z
        )
        nz = _prims_distance(prims, kind, cand, n_cand, x, y, z + h) - _prims_distance(
            prims, kind, cand, n_cand, x, y, z - h
        )
        norm = max(math.sqrt(nx * nx + ny * ny + nz * nz), 1e-12)
    return nx / norm, ny / norm, nz / norm


@_inline
def _candidates(prims, bx, by, bz, br, reach, cand):
    """Primitives whose bounding sphere comes within `reach` of a link's bounding sphere: their count."""
    n = 0
    for i in range(prims.shape[0]):
        r = br + prims[i, 15] + reach
        if (bx - prims[i, 0]) ** 2 + (by - prims[i, 1]) ** 2 + (bz - prims[i, 2]) ** 2 <= r * r:
            cand[n] = i
            n += 1
    return n


@_inline
def _scene_terms(T, geo, obs, reach, want_rows, stop_below, rows_c, rows_g, rows_self):
    """The scene spheres' part of `_terms`: `(rows, smallest clearance, stopped early)`."""
    frame_of_link, joint_frame, affects, scene, clusters, link_clusters, link_bounds, check_order = geo
    cloud_mode, prims, kind, points, cloud_grid, cloud_dims, cell_start = obs
    n = 0
    smallest = reach
    cand = np.empty(max(1, prims.shape[0]), dtype=np.int64)
    near = np.empty(3)
    for li in range(check_order.shape[0]):
        link = check_order[li]
        f = frame_of_link[link]
        bx, by, bz = _apply(T, f, link_bounds[link, 0], link_bounds[link, 1], link_bounds[link, 2])
        br = link_bounds[link, 3]
        n_cand = 0 if cloud_mode else _candidates(prims, bx, by, bz, br, reach, cand)
        if not cloud_mode and n_cand == 0:
            continue
        if _distance(obs, cand, n_cand, bx, by, bz, br + reach, True, near) > br + reach:
            continue
        for c in range(link_clusters[link], link_clusters[link + 1]):
            cx, cy, cz = _apply(T, f, clusters[c, 0], clusters[c, 1], clusters[c, 2])
            if _distance(obs, cand, n_cand, cx, cy, cz, clusters[c, 3] + reach, True, near) > clusters[c, 3] + reach:
                continue
            for s in range(int(clusters[c, 4]), int(clusters[c, 5])):
                x, y, z = _apply(T, f, scene[s, 0], scene[s, 1], scene[s, 2])
                d = _distance(obs, cand, n_cand, x, y, z, scene[s, 3] + reach, False, near)
                clearance = d - scene[s, 3]
                if clearance >= reach:
                    continue
                smallest = min(smallest, clearance)
                if not want_rows:
                    if clearance < stop_below:
                        return 0, smallest, True
                    continue
                nx, ny, nz = _normal(cloud_mode, prims, kind, cand, n_cand, x, y, z, d, near)
                rows_c[n] = clearance
                rows_self[n] = False
                _jacobian_row(T, joint_frame, affects, f, x, y, z, nx, ny, nz, rows_g[n])
                n += 1
    return n, smallest, False


@_inline
def _place_link(T, f, spheres, start, end, world):
    for s in range(start, end):
        world[s, 0], world[s, 1], world[s, 2] = _apply(T, f, spheres[s, 0], spheres[s, 1], spheres[s, 2])


@_inline
def _self_terms(T, geo, own, reach, want_rows, n, rows_c, rows_g, rows_self):
    """The self pairs' part of `_terms` (link-pair bounds, then the listed sphere pairs): `(rows, smallest gap)`."""
    frame_of_link, joint_frame, affects = geo[0], geo[1], geo[2]
    spheres, link_start, self_bounds, pair_groups, pair_list = own
    world = np.empty((spheres.shape[0], 3))
    placed = np.zeros(frame_of_link.shape[0], dtype=np.bool_)
    row = np.empty(joint_frame.shape[0])
    smallest = reach
    for g in range(pair_groups.shape[0]):
        la = pair_groups[g, 0]
        lb = pair_groups[g, 1]
        ax, ay, az = _apply(T, frame_of_link[la], self_bounds[la, 0], self_bounds[la, 1], self_bounds[la, 2])
        bx, by, bz = _apply(T, frame_of_link[lb], self_bounds[lb, 0], self_bounds[lb, 1], self_bounds[lb, 2])
        if (
            math.sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2) - self_bounds[la, 3] - self_bounds[lb, 3]
            > reach
        ):
            continue
        for link in (la, lb):
            if not placed[link]:
                placed[link] = True
                _place_link(T, frame_of_link[link], spheres, link_start[link], link_start[link + 1], world)
        for k in range(pair_groups[g, 2], pair_groups[g, 3]):
            i = pair_list[k, 0]
            j = pair_list[k, 1]
            ux, uy, uz = world[i, 0] - world[j, 0], world[i, 1] - world[j, 1], world[i, 2] - world[j, 2]
            dist = math.sqrt(ux * ux + uy * uy + uz * uz)
            gap = dist - spheres[i, 3] - spheres[j, 3]
            smallest = min(smallest, gap)
            if not want_rows:
                if gap < 0.0:
                    return n, smallest
                continue
            if gap >= reach:
                continue
            dist = max(dist, 1e-12)
            ux, uy, uz = ux / dist, uy / dist, uz / dist
            # d gap / d q = u · (J_i − J_j): the two spheres' rows with opposite normals.
            _jacobian_row(
                T, joint_frame, affects, frame_of_link[la], world[i, 0], world[i, 1], world[i, 2], ux, uy, uz, rows_g[n]
            )
            _jacobian_row(
                T, joint_frame, affects, frame_of_link[lb], world[j, 0], world[j, 1], world[j, 2], -ux, -uy, -uz, row
            )
            rows_g[n] += row
            rows_c[n] = gap
            rows_self[n] = True
            n += 1
    return n, smallest


@_jit
def _terms(q, kin, geo, obs, own, reach, self_reach, want_rows, stop_below, rows_c, rows_g, rows_self):
    """Clearances of one configuration `q`: returns (rows, smallest scene clearance, smallest self gap).

    Scene spheres are measured where their link's and cluster's bounds come within `reach` (m) of an observed
    obstacle; elsewhere the smallest clearance is reported as `reach` (a lower bound). Self pairs likewise
    within `self_reach`. With `want_rows`, every measured sphere or pair below its reach adds a row: its
    clearance in `rows_c`, its gradient in joint space in `rows_g`, `rows_self` True for a self pair. Without,
    it returns as soon as a scene clearance falls below `stop_below` or a self gap below 0 (a verdict needs no
    more). `kin`, `geo`, `obs`, `own`: the kinematics, the scene set, the observation and the self set as
    tuples of arrays (`_Kinematics.terms`)."""
    kin_parent, kin_origin, kin_joint = kin
    T = np.empty((kin_parent.shape[0], 3, 4))
    _fk(q, kin_parent, kin_origin, kin_joint, T)
    n, scene_min, stopped = _scene_terms(T, geo, obs, reach, want_rows, stop_below, rows_c, rows_g, rows_self)
    if stopped:
        return n, scene_min, self_reach
    n, self_min = _self_terms(T, geo, own, self_reach, want_rows, n, rows_c, rows_g, rows_self)
    return n, scene_min, self_min


# -- what the guard observes ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObservedObstacles:
    """The obstacles of one frame as the guard's kernels read them: primitives or a cloud's point grid.

    Build with `from_scene` (fully observed: the scene's rows, exact signed distance) or `from_cloud` (a depth
    camera's obstacle points, robot removed; nothing behind them is known). `margin` is the clearance the guard
    keeps against them."""

    cloud_mode: bool
    prims: np.ndarray
    kind: np.ndarray
    points: np.ndarray
    cloud_grid: np.ndarray
    cloud_dims: np.ndarray
    cell_start: np.ndarray
    margin: float

    @classmethod
    def from_scene(cls, cuboids: np.ndarray, cylinders: np.ndarray, margin: float = SCENE_MARGIN_M):
        from lerobot_avoid_everything.geometry.scene import CUBOID_DIM, CYLINDER_DIM, validate_scene_arrays

        cuboids = check_array("cuboids", cuboids, (None, CUBOID_DIM))
        cylinders = check_array("cylinders", cylinders, (None, CYLINDER_DIM))
        validate_scene_arrays(cuboids, cylinders)
        prims, kind = pack_primitives(cuboids, cylinders)
        empty = np.zeros((0, 3))
        return cls(False, prims, kind, empty, np.zeros(4), np.ones(3, np.int64), np.zeros(2, np.int64), margin)

    @classmethod
    def from_cloud(cls, points: np.ndarray, margin: float = CLOUD_MARGIN_M):
        points = check_array("points", points, (None, 3))
        points = points[np.isfinite(points).all(axis=1)]
        if len(points) == 0:  # nothing seen: a grid of one empty cell
            return cls(
                True,
                np.zeros((0, 19)),
                np.zeros(0, np.int64),
                np.zeros((0, 3)),
                np.array([0, 0, 0, 1.0]),
                np.ones(3, np.int64),
                np.zeros(2, np.int64),
                margin,
            )
        low = points.min(axis=0)
        dims = np.floor((points.max(axis=0) - low) / _CLOUD_CELL_M).astype(np.int64) + 1
        ijk = np.floor((points - low) / _CLOUD_CELL_M).astype(np.int64)
        cell = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        order = np.argsort(cell, kind="stable")
        counts = np.bincount(cell, minlength=int(dims.prod()))
        cell_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        grid = np.array([*low, _CLOUD_CELL_M])
        return cls(
            True,
            np.zeros((0, 19)),
            np.zeros(0, np.int64),
            np.ascontiguousarray(points[order]),
            grid,
            dims,
            cell_start,
            margin,
        )


_CACHE: OrderedDict[bytes, ObservedObstacles] = OrderedDict()
_CACHE_SIZE = 64


def observed_obstacles(cuboids=None, cylinders=None, cloud=None, margin: float | None = None) -> ObservedObstacles:
    """`ObservedObstacles` of a frame (its `margin`: `SCENE_MARGIN_M` or `CLOUD_MARGIN_M` unless given), cached by
    content: a batch's scene, or a camera's static frame, is built once however many steps read it."""
    arrays = (cloud,) if cloud is not None else (cuboids, cylinders)
    if any(a is None for a in arrays):
        raise ValueError("observed_obstacles needs the scene's `cuboids` and `cylinders`, or a `cloud`")
    if margin is None:
        margin = CLOUD_MARGIN_M if cloud is not None else SCENE_MARGIN_M
    if not (math.isfinite(margin) and 0.0 <= margin <= 0.2):
        raise ValueError(f"the guard's `margin` must be in [0, 0.2] m, got {margin}")
    arrays = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in arrays)
    digest = hashlib.blake2b(digest_size=16)
    digest.update(repr(float(margin)).encode())
    for a in arrays:
        digest.update(str(a.shape).encode())
        digest.update(a.tobytes())
    key = (b"c" if cloud is not None else b"s") + digest.digest()
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    build = ObservedObstacles.from_cloud if cloud is not None else ObservedObstacles.from_scene
    built = build(*arrays, margin=float(margin))
    _CACHE[key] = built
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return built


# -- the guard -----------------------------------------------------------------------------------------------
class _Kinematics:
    """The robot arrays of the checker plus what Jacobians need: each joint's frame, which frames it moves; and
    the row buffers the kernel writes (one set per process: the guard is not meant to be called from threads)."""

    _instance: _Kinematics | None = None

    def __init__(self) -> None:
        r = _RobotArrays.get()
        self.r = r
        n_frames = len(r.kin_parent)
        self.joint_frame = np.array([int(np.flatnonzero(r.kin_joint == j)[0]) for j in range(DOF)], dtype=np.int64)
        self.affects = np.zeros((n_frames, DOF), dtype=np.bool_)
        for f in range(n_frames):
            g = f
            while g >= 0:
                if r.kin_joint[g] >= 0:
                    self.affects[f, r.kin_joint[g]] = True
                g = r.kin_parent[g]
        n_rows = len(r.scene) + len(r.pair_list)
        self.rows_c = np.empty(n_rows)
        self.rows_g = np.empty((n_rows, DOF))
        self.rows_self = np.empty(n_rows, dtype=np.bool_)
        self.lower = np.asarray(JOINT_LIMITS_LOWER, dtype=np.float64)
        self.upper = np.asarray(JOINT_LIMITS_UPPER, dtype=np.float64)

    @classmethod
    def get(cls) -> _Kinematics:
        if cls._instance is None:
            cls._instance = cls()
        return cls._instance

    def terms(self, q, obs: ObservedObstacles, reach, self_reach, want_rows, stop_below=-math.inf):
        r = self.r
        kin = (r.kin_parent, r.kin_origin, r.kin_joint)
        geo = (
            r.frame_of_link,
            self.joint_frame,
            self.affects,
            r.scene,
            r.clusters,
            r.link_clusters,
            r.link_bounds,
            r.check_order,
        )
        seen = (obs.cloud_mode, obs.prims, obs.kind, obs.points, obs.cloud_grid, obs.cloud_dims, obs.cell_start)
        own = (r.spheres, r.link_start, r.self_bounds, r.pair_groups, r.pair_list)
        return _terms(
            q,
            kin,
            geo,
            seen,
            own,
            float(reach),
            float(self_reach),
            want_rows,
            float(stop_below),
            self.rows_c,
            self.rows_g,
            self.rows_self,
        )


def clearances(q: np.ndarray, obstacles: ObservedObstacles, reach: float = 0.05) -> tuple[float, float]:
    """`(smallest scene-sphere clearance, smallest self-pair gap)` of one configuration `(7,)`, m; exact below
    `reach`, else `reach` (a lower bound)."""
    q = check_array("q", q, (DOF,))
    _, scene_min, self_min = _Kinematics.get().terms(q, obstacles, reach, reach, False)
    return float(scene_min), float(self_min)


@dataclass(frozen=True)
class GuardResult:
    q: np.ndarray  # (7,) the configuration to command
    status: str  # one of STATUSES
    reason: str  # empty when clear


def _clear(k: _Kinematics, q, obs: ObservedObstacles, scene_floor: float) -> bool:
    if not ((q >= k.lower).all() and (q <= k.upper).all()):
        return False
    _, scene_min, self_min = k.terms(q, obs, scene_floor + 1e-9, 1e-9, False, stop_below=scene_floor)
    return scene_min >= scene_floor and self_min >= 0.0


def _motion_clear(k: _Kinematics, q0, q1, obs: ObservedObstacles, resolution: float) -> bool:
    """Every state of the segment q0 -> q1 at `resolution` (q0 excluded, q1 included) collision-free."""
    n = max(1, int(math.ceil(float(np.abs(q1 - q0).max()) / resolution)))
    return all(_clear(k, q0 + (q1 - q0) * (i / n), obs, 0.0) for i in range(1, n + 1))


def _rows(k: _Kinematics, x, obs: ObservedObstacles, target: float, weight: float):
    """The clearance rows near `x`, linearised there: `(G, h)` with `G x' >= h` the linear model of "every sphere
    `target` clear, every self pair `SELF_TARGET_M` apart" for an end state that moves `weight` times as far as the
    state `x` itself."""
    n, _, _ = k.terms(x, obs, target + _TERM_REACH_M, SELF_TARGET_M + _TERM_REACH_M, True)
    c, G, is_self = k.rows_c[:n], weight * k.rows_g[:n], k.rows_self[:n]
    goal = np.where(is_self, SELF_TARGET_M, target)
    return G, goal - c + G @ x


def _nearest_feasible(action, G, h):
    """argmin |x − action| subject to G x >= h (a least-distance problem, solved through NNLS as Lawson and
    Hanson do), or None where the rows admit no solution."""
    if len(h) == 0 or (G @ action >= h).all():
        return action.copy()
    E = np.vstack([G.T, (h - G @ action)[None]])
    f = np.zeros(DOF + 1)
    f[-1] = 1.0
    u, _ = nnls(E, f, maxiter=50 * len(h))
    r = E @ u - f
    if abs(r[-1]) < 1e-12:
        return None
    return action - r[:DOF] / r[-1]


def _project(k: _Kinematics, q, action, obs: ObservedObstacles, target: float, resolution: float, start):
    """A configuration near `action` whose end state clears by `target` and whose motion from `q` stays clear,
    by sequential linearisation around the action, then each iterate, and the states along its motion (a state a
    fraction t along moves t times as far as the end, so its rows are scaled by t). Linearised around the action,
    the rows are the surfaces it penetrates: the step keeps its motion along them and loses only what goes into
    them (linearised around `q`, every surface the step would meet counts, and in a corner the nearest clear
    configuration is `q` itself: a stall). `start` is the first point linearised around. The first iterate that
    passes the checks, or None.

    Every iterate stays within `PROJECTION_STEP_FACTOR` times the network's own step of `q` (no joint moves
    farther than that times the action's largest joint move): an iterate that wandered off would cost a chord of
    states, each with its rows, for every radian it went (the slowest changed step was 50 ms, its iterates 0.5 rad
    out), and the guard commands no jump the network did not ask for."""
    reach = PROJECTION_STEP_FACTOR * float(np.abs(action - q).max())
    lower, upper = np.maximum(k.lower, q - reach), np.minimum(k.upper, q + reach)
    x = np.clip(start, lower, upper)
    for _ in range(PROJECTION_ITERATIONS):
        G, h = _rows(k, x, obs, target, 1.0)
        blocks, bounds = [G], [h]
        n = int(math.ceil(float(np.abs(x - q).max()) / _CHORD_SPACING_RAD))
        for i in range(1, n):
            s_t = q + (i / n) * (x - q)
            G_t, h_t = _rows(k, s_t, obs, PROJECTION_OVERSHOOT_M, i / n)
            # `_rows` linearises around s_t itself; the end state moves from x, so shift by G_t (x − s_t)
            blocks.append(G_t)
            bounds.append(h_t + G_t @ (x - s_t))
        x_new = _nearest_feasible(action, np.concatenate(blocks), np.concatenate(bounds))
        if x_new is None:
            return None
        x = np.clip(x_new, lower, upper)
        if _clear(k, x, obs, target - PROJECTION_OVERSHOOT_M) and _motion_clear(k, q, x, obs, resolution):
            return x
    return None


def _clear_step(k: _Kinematics, q, action, obstacles: ObservedObstacles, floor: float, resolution: float):
    """`(configuration, status)` for one wanted step from `q`, or None where nothing clear is found."""
    if _clear(k, action, obstacles, floor) and _motion_clear(k, q, action, obstacles, resolution):
        return action, CLEAR
    # Around the action first (keeps the motion along the surfaces); around `q`, where the linear model is exact
    # and which is clear, when that does not converge.
    for start in (action, q):
        projected = _project(k, q, action, obstacles, obstacles.margin + PROJECTION_OVERSHOOT_M, resolution, start)
        if projected is not None:  # clear at the margin, which is at least `floor`
            return projected, PROJECTED
    # Nothing clear near the action, reached by a clear motion: a shorter step along it.
    toward = np.clip(action, k.lower, k.upper)
    for t in (0.5, 0.25):
        x = q + t * (toward - q)
        if _clear(k, x, obstacles, floor) and _motion_clear(k, q, x, obstacles, resolution):
            return x, SHORTENED
    return None


def guard(
    q: np.ndarray, action: np.ndarray, obstacles: ObservedObstacles, resolution: float = EDGE_RESOLUTION_RAD
) -> GuardResult:
    """A configuration the arm may be commanded to from `q`: `action` itself when clear, else the nearest clear
    configuration found by projection or a shorter step, else `q` (held) with the reason.

    Clear: every scene sphere `obstacles.margin` from the obstacles (or, where `q` itself is nearer, no nearer
    than `q`), no self-collision, inside the joint limits, and the motion from `q` collision-free."""
    q = check_array("q", q, (DOF,))
    action = check_array("action", action, (DOF,))
    if not (np.isfinite(q).all() and np.isfinite(action).all()):
        raise ValueError(f"guard needs finite configurations, got q={q.tolist()} action={action.tolist()}")
    k = _Kinematics.get()
    scene_q, self_q = clearances(q, obstacles, reach=obstacles.margin + 1e-9)
    if scene_q < 0.0 or self_q < 0.0:
        what = "the observed obstacles" if scene_q < 0.0 else "itself"
        return GuardResult(q, HELD, f"the current configuration is in collision with {what}")
    # Inside the margin already (a start near a wall): no step may go nearer than where it is.
    floor = min(obstacles.margin, scene_q)
    step = _clear_step(k, q, action, obstacles, floor, resolution)
    if step is None:
        return GuardResult(q, HELD, "no clear configuration near the action that a clear motion reaches")
    return GuardResult(step[0], step[1], "")


def warm_up() -> None:
    """One blocked step, from a cloud and from primitives: the first projection pays for loading the compiled
    kernels and for the solver's first call (up to a second on a loaded machine), which a control loop must not
    pay on its first blocked tick."""
    from lerobot_avoid_everything.collision.fast import sphere_centers_numpy
    from lerobot_avoid_everything.robot.constants import NEUTRAL_CONFIG

    q = np.asarray(NEUTRAL_CONFIG, dtype=np.float64)
    action = q + np.array([0.0, 0.15, 0.0, 0.1, 0.0, 0.0, 0.0])
    hand = sphere_centers_numpy(action)[-1]  # a finger's sphere: where the step goes
    guard(q, action, observed_obstacles(cloud=hand[None] + np.random.default_rng(0).normal(0, 0.02, (64, 3))))
    box = np.array([[*hand, 1, 0, 0, 0, 0.04, 0.04, 0.04]])
    guard(q, action, observed_obstacles(box, np.zeros((0, 9))))
