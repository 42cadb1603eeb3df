"""Collision checking for planners: single configurations, batches and edges, compiled with numba.

A sampling planner asks "is this configuration valid?" millions of times, one configuration at a time, so this
path avoids torch entirely: the forward kinematics of the description and the sphere model are compiled once
(numba, cached on disk), the scene is packed into flat arrays once per checker, and each query stops at the
first collision. Self-collision comes first (it rejects more random configurations): the self set's pairs behind
link-pair bounds, distal link pairs first, and per sphere the other link's bound; link pairs two or three joints
apart take exact shortcuts tabulated once over those angles (`_self_tables`). The scene test is
three-level: a link's bounding sphere against the primitives listed in its centre's cell of a 10 cm grid
(`_build_grid`, built per checker; conservative, so the verdicts are those of testing every primitive), each
by its bounding sphere, its axis-aligned box, then its SDF; then the bounding spheres of that link's clusters of
scene spheres (about 16 each, `robot.spheres.cluster_spheres`), then the spheres of a cluster that comes close.
A sphere's centre is moved to the base frame only when its cluster is reached, so the thousand-odd spheres of
the scene set cost little where the arm is far from everything. Edges are checked in van der Corput order
(`motion_valid`) or in OMPL's discrete motion validator's order with the states counted (`edge_checks`, the
expert's edge test). Same model and same answers as `collision.batched` (tests compare the two).
"""

from __future__ import annotations

import math

import numpy as np

from lerobot_avoid_everything._validation import check_array
from lerobot_avoid_everything.geometry.scene import CUBOID_DIM, CYLINDER_DIM, validate_scene_arrays
from lerobot_avoid_everything.robot.constants import (
    DOF,
    GEOMETRY_LINKS,
    JOINT_LIMITS_LOWER,
    JOINT_LIMITS_UPPER,
    JOINT_NAMES,
    SCENE_COLLISION_LINKS,
)
from lerobot_avoid_everything.robot.description import JOINTS, LINKS
from lerobot_avoid_everything.robot.spheres import SphereSet, bounding_sphere, cluster_spheres, sphere_model
from lerobot_avoid_everything.robot.urdf_meshes import pose_matrix

try:
    import numba

    _jit = numba.njit(cache=True, nogil=True)
    # Numba-level inlining: the per-configuration kernel takes many array arguments, and a real call per
    # configuration (arguments passed as structs) costs more than the checking itself.
    _inline = numba.njit(cache=True, nogil=True, inline="always")
except ImportError as exc:  # pragma: no cover - numba is a hard dependency, this names it if it is missing
    raise ImportError("lerobot_avoid_everything.collision.fast needs numba (`pip install numba`)") from exc

# Distal links first: they are the ones that meet obstacles, so colliding configurations exit early.
_CHECK_ORDER = tuple(reversed([GEOMETRY_LINKS.index(n) for n in SCENE_COLLISION_LINKS]))


def _kinematic_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Frames up to the last geometry link: parent index, fixed origin (3x4), joint index (-1 fixed)."""
    names = [link.name for link in LINKS]
    last = max(names.index(n) for n in GEOMETRY_LINKS)
    names = names[: last + 1]
    by_child = {j.child: j for j in JOINTS}
    parent = np.full(len(names), -1, dtype=np.int64)
    origin = np.zeros((len(names), 3, 4))
    joint = np.full(len(names), -1, dtype=np.int64)
    origin[0, :, :3] = np.eye(3)
    for f, name in enumerate(names[1:], start=1):
        j = by_child[name]
        parent[f] = names.index(j.parent)
        origin[f] = pose_matrix(j.xyz, j.rpy)[:3]
        if j.revolute:
            joint[f] = JOINT_NAMES.index(j.name)
    frame_of_link = np.array([names.index(n) for n in GEOMETRY_LINKS], dtype=np.int64)
    return parent, origin, joint, frame_of_link


@_inline
def _fk(q, parent, origin, joint, out):
    for f in range(parent.shape[0]):
        p = parent[f]
        if p < 0:
            for r in range(3):
                for c in range(4):
                    out[f, r, c] = origin[f, r, c]
        else:
            for r in range(3):
                a0 = out[p, r, 0]
                a1 = out[p, r, 1]
                a2 = out[p, r, 2]
                out[f, r, 0] = a0 * origin[f, 0, 0] + a1 * origin[f, 1, 0] + a2 * origin[f, 2, 0]
                out[f, r, 1] = a0 * origin[f, 0, 1] + a1 * origin[f, 1, 1] + a2 * origin[f, 2, 1]
                out[f, r, 2] = a0 * origin[f, 0, 2] + a1 * origin[f, 1, 2] + a2 * origin[f, 2, 2]
                out[f, r, 3] = a0 * origin[f, 0, 3] + a1 * origin[f, 1, 3] + a2 * origin[f, 2, 3] + out[p, r, 3]
        j = joint[f]
        if j >= 0:
            cq = math.cos(q[j])
            sq = math.sin(q[j])
            for r in range(3):
                a = out[f, r, 0]
                b = out[f, r, 1]
                out[f, r, 0] = cq * a + sq * b
                out[f, r, 1] = -sq * a + cq * b


@_inline
def _apply(T, f, x, y, z):
    return (
        T[f, 0, 0] * x + T[f, 0, 1] * y + T[f, 0, 2] * z + T[f, 0, 3],
        T[f, 1, 0] * x + T[f, 1, 1] * y + T[f, 1, 2] * z + T[f, 1, 3],
        T[f, 2, 0] * x + T[f, 2, 1] * y + T[f, 2, 2] * z + T[f, 2, 3],
    )


# The primitives' rows are read in place (`prims[i, k]`): a row view (`prims[i]`) passed to a compiled call
# costs reference counting on every call (about a tenth of a free configuration's check, measured).
@_inline
def _box_sdf(prims, i, x, y, z):
    dx = x - prims[i, 0]
    dy = y - prims[i, 1]
    dz = z - prims[i, 2]
    # prims[i, 3:12] is R row-major; local = R^T d
    qx = abs(prims[i, 3] * dx + prims[i, 6] * dy + prims[i, 9] * dz) - prims[i, 12]
    qy = abs(prims[i, 4] * dx + prims[i, 7] * dy + prims[i, 10] * dz) - prims[i, 13]
    qz = abs(prims[i, 5] * dx + prims[i, 8] * dy + prims[i, 11] * dz) - prims[i, 14]
    m = max(qx, max(qy, qz))
    if m <= 0.0:
        return m
    ox = max(qx, 0.0)
    oy = max(qy, 0.0)
    oz = max(qz, 0.0)
    return math.sqrt(ox * ox + oy * oy + oz * oz)


@_inline
def _cylinder_sdf(prims, i, x, y, z):
    dx = x - prims[i, 0]
    dy = y - prims[i, 1]
    dz = z - prims[i, 2]
    lx = prims[i, 3] * dx + prims[i, 6] * dy + prims[i, 9] * dz
    ly = prims[i, 4] * dx + prims[i, 7] * dy + prims[i, 10] * dz
    lz = prims[i, 5] * dx + prims[i, 8] * dy + prims[i, 11] * dz
    a = math.sqrt(lx * lx + ly * ly) - prims[i, 12]
    b = abs(lz) - prims[i, 13]
    m = max(a, b)
    if m <= 0.0:
        return m
    oa = max(a, 0.0)
    ob = max(b, 0.0)
    return math.sqrt(oa * oa + ob * ob)


@_inline
def _prim_sdf(prims, i, kind, x, y, z):
    if kind[i] == 0:
        return _box_sdf(prims, i, x, y, z)
    return _cylinder_sdf(prims, i, x, y, z)


@_inline
def _cluster_hit(T, f, scene, clusters, c, prims, kind, i, margin):
    """True when a sphere of cluster `c` (row [x, y, z, bound radius, first sphere, end]) nears primitive i."""
    cx, cy, cz = _apply(T, f, clusters[c, 0], clusters[c, 1], clusters[c, 2])
    if _prim_sdf(prims, i, kind, cx, cy, cz) > clusters[c, 3] + margin:
        return False
    for s in range(int(clusters[c, 4]), int(clusters[c, 5])):
        x, y, z = _apply(T, f, scene[s, 0], scene[s, 1], scene[s, 2])
        if _prim_sdf(prims, i, kind, x, y, z) < scene[s, 3] + margin:
            return True
    return False


@_inline
def _grid_cell(grid, grid_dims, x, y, z):
    """The broad-phase cell of a point, or the last index (the list of every primitive) outside the grid."""
    # grid[4] is 1 / cell size; truncation is the floor on the grid's non-negative side
    fx = (x - grid[0]) * grid[4]
    fy = (y - grid[1]) * grid[4]
    fz = (z - grid[2]) * grid[4]
    nx, ny, nz = grid_dims[0], grid_dims[1], grid_dims[2]
    if 0.0 <= fx < nx and 0.0 <= fy < ny and 0.0 <= fz < nz:
        return (int(fx) * ny + int(fy)) * nz + int(fz)
    return nx * ny * nz


@_inline
def _scene_hit(
    T,
    frame_of_link,
    scene,
    clusters,
    link_clusters,
    link_bounds,
    check_order,
    prims,
    kind,
    margin,
    grid,
    grid_dims,
    cell_start,
    cell_prims,
):
    """True when a scene-set sphere of a scene-checked link comes within `margin` of a primitive: per link, the
    primitives listed in the broad-phase cell of its bounding sphere's centre (`_build_grid`), its bounding
    sphere against each one's bounding sphere and axis-aligned box, then its SDF, then the link's clusters."""
    for li in range(check_order.shape[0]):
        link = check_order[li]
        f = frame_of_link[link]
        bx, by, bz = _apply(T, f, link_bounds[link, 0], link_bounds[link, 1], link_bounds[link, 2])
        br = link_bounds[link, 3]
        cell = _grid_cell(grid, grid_dims, bx, by, bz)
        for k in range(cell_start[cell], cell_start[cell + 1]):
            i = cell_prims[k]
            # prims[i, 15] is the primitive's bounding radius, prims[i, 16:19] the half sizes of its axis-aligned
            # box: the sphere test is cheap, the box test prunes the thin slabs (shelves, walls) that it passes.
            dx = bx - prims[i, 0]
            dy = by - prims[i, 1]
            dz = bz - prims[i, 2]
            reach = br + prims[i, 15] + margin
            if dx * dx + dy * dy + dz * dz > reach * reach:
                continue
            reach = br + margin
            if abs(dx) > prims[i, 16] + reach or abs(dy) > prims[i, 17] + reach or abs(dz) > prims[i, 18] + reach:
                continue
            if _prim_sdf(prims, i, kind, bx, by, bz) > br + margin:
                continue
            for c in range(link_clusters[link], link_clusters[link + 1]):
                if _cluster_hit(T, f, scene, clusters, c, prims, kind, i, margin):
                    return True
    return False


@_inline
def _place_spheres(T, f, spheres, start, end, world):
    for s in range(start, end):
        x, y, z = _apply(T, f, spheres[s, 0], spheres[s, 1], spheres[s, 2])
        world[s, 0] = x
        world[s, 1] = y
        world[s, 2] = z


@_inline
def _self_table_verdict(q, self_table_index, self_table_grid, self_table, t):
    """Table t's verdict at `q`: 0 every pair of its link pairs is apart, 1 one overlaps, -1 it cannot tell
    (within the table's band of contact, `q` off the table, or t = -1: no table)."""
    if t < 0:
        return -1
    # self_table_index[t] = [joint 1, joint 2, nodes 1, nodes 2, offset], self_table_grid[t] = [lowest angle 1,
    # lowest angle 2, 1 / step 1, 1 / step 2, band]; +0.5 and truncation pick the nearest node.
    f1 = (q[self_table_index[t, 0]] - self_table_grid[t, 0]) * self_table_grid[t, 2] + 0.5
    f2 = (q[self_table_index[t, 1]] - self_table_grid[t, 1]) * self_table_grid[t, 3] + 0.5
    n1 = self_table_index[t, 2]
    n2 = self_table_index[t, 3]
    if not (0.0 <= f1 < n1 and 0.0 <= f2 < n2):
        return -1
    d = self_table[self_table_index[t, 4] + int(f1) * n2 + int(f2)]
    band = self_table_grid[t, 4]
    if d > band:
        return 0
    if d < -band:
        return 1
    return -1


@_inline
def _pairs_hit(spheres, pair_list, run_end, world, bound, rb, start, end):
    """True when one of the sphere pairs `pair_list[start:end]` (placed in `world`) overlaps; a first sphere
    that does not reach the second link's bound (`world[bound]`, radius `rb`) skips its run of pairs."""
    k = start
    while k < end:
        i = pair_list[k, 0]
        rr = spheres[i, 3] + rb
        d2 = (
            (world[i, 0] - world[bound, 0]) ** 2
            + (world[i, 1] - world[bound, 1]) ** 2
            + (world[i, 2] - world[bound, 2]) ** 2
        )
        if d2 > rr * rr:
            k = run_end[k]
            continue
        j = pair_list[k, 1]
        rr = spheres[i, 3] + spheres[j, 3]
        d2 = (world[i, 0] - world[j, 0]) ** 2 + (world[i, 1] - world[j, 1]) ** 2 + (world[i, 2] - world[j, 2]) ** 2
        if d2 < rr * rr:
            return True
        k += 1
    return False


@_inline
def _within(q, joint_limits):
    inside = True
    for j in range(q.shape[0]):
        inside &= joint_limits[0, j] <= q[j] <= joint_limits[1, j]
    return inside


@_inline
def _place_spheres_of(T, frame_of_link, link_spheres, world, first):
    """`world[first + link]` = the centre of `link_spheres[link]` (one sphere per link, radius > 0)."""
    for link in range(frame_of_link.shape[0]):
        if link_spheres[link, 3] > 0.0:
            x, y, z = _apply(
                T, frame_of_link[link], link_spheres[link, 0], link_spheres[link, 1], link_spheres[link, 2]
            )
            world[first + link, 0] = x
            world[first + link, 1] = y
            world[first + link, 2] = z


@_inline
def _self_hit(
    q,
    T,
    frame_of_link,
    spheres,
    link_start,
    self_bounds,
    pair_groups,
    pair_list,
    run_end,
    self_table_index,
    self_table_grid,
    self_table,
    joint_limits,
    world,
):
    """True when a listed sphere pair overlaps. Link-pair bounding spheres first; then, for a link pair two
    joints apart, its separation table (`_self_tables`); then, per sphere of the first link, its distance to the
    second link's bound, which skips its pairs (`run_end`) when it cannot reach."""
    S = spheres.shape[0]
    placed = 0  # bit l: link l's spheres are in `world` for this configuration
    inside = _within(q, joint_limits)
    _place_spheres_of(T, frame_of_link, self_bounds, world, S)
    for g in range(pair_groups.shape[0]):
        if inside and pair_groups[g, 4] == _SELF_FREE:
            continue
        la = pair_groups[g, 0]
        lb = pair_groups[g, 1]
        reach = self_bounds[la, 3] + self_bounds[lb, 3]
        d2 = (
            (world[S + la, 0] - world[S + lb, 0]) ** 2
            + (world[S + la, 1] - world[S + lb, 1]) ** 2
            + (world[S + la, 2] - world[S + lb, 2]) ** 2
        )
        if d2 > reach * reach:
            continue
        verdict = _self_table_verdict(q, self_table_index, self_table_grid, self_table, pair_groups[g, 4])
        if verdict == 1:
            return True
        if verdict == 0:
            continue
        for link in (la, lb):
            if not (placed >> link) & 1:
                placed |= 1 << link
                _place_spheres(T, frame_of_link[link], spheres, link_start[link], link_start[link + 1], world)
        if _pairs_hit(
            spheres, pair_list, run_end, world, S + lb, self_bounds[lb, 3], pair_groups[g, 2], pair_groups[g, 3]
        ):
            return True
    return False


@_inline
def _config_valid(
    q,
    kin_parent,
    kin_origin,
    kin_joint,
    frame_of_link,
    scene,
    clusters,
    link_clusters,
    link_bounds,
    check_order,
    prims,
    kind,
    margin,
    grid,
    grid_dims,
    cell_start,
    cell_prims,
    spheres,
    link_start,
    self_bounds,
    pair_groups,
    pair_list,
    run_end,
    self_table_index,
    self_table_grid,
    self_table,
    joint_limits,
    T,
    world,
):
    """1 valid, 0 collision, -1 non-finite `q`; `T` (F, 3, 4) and `world` (self-set S + links, 3) are workspaces."""
    for j in range(q.shape[0]):
        if not math.isfinite(q[j]):
            return -1
    _fk(q, kin_parent, kin_origin, kin_joint, T)
    # Self-collision first: it costs about what the scene test costs and rejects more random configurations.
    if pair_groups.shape[0] > 0 and _self_hit(
        q,
        T,
        frame_of_link,
        spheres,
        link_start,
        self_bounds,
        pair_groups,
        pair_list,
        run_end,
        self_table_index,
        self_table_grid,
        self_table,
        joint_limits,
        world,
    ):
        return 0
    if _scene_hit(
        T,
        frame_of_link,
        scene,
        clusters,
        link_clusters,
        link_bounds,
        check_order,
        prims,
        kind,
        margin,
        grid,
        grid_dims,
        cell_start,
        cell_prims,
    ):
        return 0
    return 1


@_jit
def _batch_valid(
    qs,
    kin_parent,
    kin_origin,
    kin_joint,
    frame_of_link,
    scene,
    clusters,
    link_clusters,
    link_bounds,
    check_order,
    prims,
    kind,
    margin,
    grid,
    grid_dims,
    cell_start,
    cell_prims,
    spheres,
    link_start,
    self_bounds,
    pair_groups,
    pair_list,
    run_end,
    self_table_index,
    self_table_grid,
    self_table,
    joint_limits,
    out,
):
    T = np.empty((kin_parent.shape[0], 3, 4))
    world = np.empty((spheres.shape[0] + frame_of_link.shape[0], 3))
    for n in range(qs.shape[0]):
        out[n] = _config_valid(
            qs[n],
            kin_parent,
            kin_origin,
            kin_joint,
            frame_of_link,
            scene,
            clusters,
            link_clusters,
            link_bounds,
            check_order,
            prims,
            kind,
            margin,
            grid,
            grid_dims,
            cell_start,
            cell_prims,
            spheres,
            link_start,
            self_bounds,
            pair_groups,
            pair_list,
            run_end,
            self_table_index,
            self_table_grid,
            self_table,
            joint_limits,
            T,
            world,
        )


@_jit
def _motion_valid(
    q0,
    q1,
    resolution,
    kin_parent,
    kin_origin,
    kin_joint,
    frame_of_link,
    scene,
    clusters,
    link_clusters,
    link_bounds,
    check_order,
    prims,
    kind,
    margin,
    grid,
    grid_dims,
    cell_start,
    cell_prims,
    spheres,
    link_start,
    self_bounds,
    pair_groups,
    pair_list,
    run_end,
    self_table_index,
    self_table_grid,
    self_table,
    joint_limits,
):
    """Check the straight joint-space segment q0 -> q1 at `resolution` (rad, max-norm), q0 excluded.

    Intermediate states go in van der Corput order (midpoint first, then quarters, ...) so that a collision
    anywhere along the edge is found after few checks.
    """
    T = np.empty((kin_parent.shape[0], 3, 4))
    world = np.empty((spheres.shape[0] + frame_of_link.shape[0], 3))
    q = np.empty(q0.shape[0])
    span = 0.0
    for j in range(q0.shape[0]):
        span = max(span, abs(q1[j] - q0[j]))
    n = max(1, int(math.ceil(span / resolution)))
    r = _config_valid(
        q1,
        kin_parent,
        kin_origin,
        kin_joint,
        frame_of_link,
        scene,
        clusters,
        link_clusters,
        link_bounds,
        check_order,
        prims,
        kind,
        margin,
        grid,
        grid_dims,
        cell_start,
        cell_prims,
        spheres,
        link_start,
        self_bounds,
        pair_groups,
        pair_list,
        run_end,
        self_table_index,
        self_table_grid,
        self_table,
        joint_limits,
        T,
        world,
    )
    if r != 1:
        return r
    bits = 0
    while (1 << bits) < n:
        bits += 1
    for k in range(1, 1 << bits):
        # bit-reversed k over `bits` bits gives the van der Corput sequence on the grid 1/2^bits
        rev = 0
        x = k
        for _ in range(bits):
            rev = (rev << 1) | (x & 1)
            x >>= 1
        t = rev / (1 << bits)
        step = int(round(t * n))
        if step <= 0 or step >= n:
            continue
        alpha = step / n
        for j in range(q0.shape[0]):
            q[j] = q0[j] + alpha * (q1[j] - q0[j])
        r = _config_valid(
            q,
            kin_parent,
            kin_origin,
            kin_joint,
            frame_of_link,
            scene,
            clusters,
            link_clusters,
            link_bounds,
            check_order,
            prims,
            kind,
            margin,
            grid,
            grid_dims,
            cell_start,
            cell_prims,
            spheres,
            link_start,
            self_bounds,
            pair_groups,
            pair_list,
            run_end,
            self_table_index,
            self_table_grid,
            self_table,
            joint_limits,
            T,
            world,
        )
        if r != 1:
            return r
    return 1


@_jit
def _edge_bisection(
    q0,
    q1,
    segments,
    kin_parent,
    kin_origin,
    kin_joint,
    frame_of_link,
    scene,
    clusters,
    link_clusters,
    link_bounds,
    check_order,
    prims,
    kind,
    margin,
    grid,
    grid_dims,
    cell_start,
    cell_prims,
    spheres,
    link_start,
    self_bounds,
    pair_groups,
    pair_list,
    run_end,
    self_table_index,
    self_table_grid,
    self_table,
    joint_limits,
):
    """OMPL's `DiscreteMotionValidator::checkMotion(s1, s2)` on the segment q0 -> q1 cut into `segments`: q1,
    then the midpoints of a breadth-first bisection of states 1 .. segments - 1, interpolated as OMPL's
    `RealVectorStateSpace` does. Returns (1 valid, 0 collision, -1 non-finite) and the states checked, so that
    a planner counting its validity checks stops where it would with per-state callbacks."""
    T = np.empty((kin_parent.shape[0], 3, 4))
    world = np.empty((spheres.shape[0] + frame_of_link.shape[0], 3))
    q = np.empty(q0.shape[0])
    r = _config_valid(
        q1,
        kin_parent,
        kin_origin,
        kin_joint,
        frame_of_link,
        scene,
        clusters,
        link_clusters,
        link_bounds,
        check_order,
        prims,
        kind,
        margin,
        grid,
        grid_dims,
        cell_start,
        cell_prims,
        spheres,
        link_start,
        self_bounds,
        pair_groups,
        pair_list,
        run_end,
        self_table_index,
        self_table_grid,
        self_table,
        joint_limits,
        T,
        world,
    )
    checks = 1
    if r != 1 or segments < 2:
        return r, checks
    # A FIFO of (first, last) index ranges; each range is pushed once, so `segments` slots suffice.
    lo = np.empty(segments, dtype=np.int64)
    hi = np.empty(segments, dtype=np.int64)
    lo[0], hi[0] = 1, segments - 1
    head, tail = 0, 1
    while head < tail:
        a, b = lo[head], hi[head]
        head += 1
        mid = (a + b) // 2
        t = mid / segments
        for j in range(q0.shape[0]):
            q[j] = q0[j] + (q1[j] - q0[j]) * t
        r = _config_valid(
            q,
            kin_parent,
            kin_origin,
            kin_joint,
            frame_of_link,
            scene,
            clusters,
            link_clusters,
            link_bounds,
            check_order,
            prims,
            kind,
            margin,
            grid,
            grid_dims,
            cell_start,
            cell_prims,
            spheres,
            link_start,
            self_bounds,
            pair_groups,
            pair_list,
            run_end,
            self_table_index,
            self_table_grid,
            self_table,
            joint_limits,
            T,
            world,
        )
        checks += 1
        if r != 1:
            return r, checks
        if a < mid:
            lo[tail], hi[tail] = a, mid - 1
            tail += 1
        if b > mid:
            lo[tail], hi[tail] = mid + 1, b
            tail += 1
    return 1, checks


def _rotation_rows(quats: np.ndarray) -> np.ndarray:
    """Rotation matrices of wxyz quaternions `(N, 4)`, row-major `(N, 9)` float64 (once per scene)."""
    import torch

    from lerobot_avoid_everything.geometry.transforms import quaternion_to_matrix

    return quaternion_to_matrix(torch.as_tensor(quats, dtype=torch.float64)).numpy().reshape(-1, 9)


def pack_primitives(cuboids: np.ndarray, cylinders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scene rows -> `(P, 19)` float64 [centre, R row-major, half sizes (or r, h/2, 0), bounding radius, half
    sizes of the axis-aligned bounding box], kinds (0 box, 1 cylinder)."""
    cub = cuboids[(cuboids != 0).any(-1)]
    cyl = cylinders[(cylinders != 0).any(-1)]
    prims = np.zeros((len(cub) + len(cyl), 19))
    kind = np.zeros(len(prims), dtype=np.int64)
    if len(cub):
        prims[: len(cub), :3] = cub[:, :3]
        prims[: len(cub), 3:12] = _rotation_rows(cub[:, 3:7])
        prims[: len(cub), 12:15] = 0.5 * cub[:, 7:10]
        prims[: len(cub), 15] = np.linalg.norm(0.5 * cub[:, 7:10], axis=-1)
    if len(cyl):
        k = len(cub)
        prims[k:, :3] = cyl[:, :3]
        prims[k:, 3:12] = _rotation_rows(cyl[:, 3:7])
        prims[k:, 12] = cyl[:, 7]
        prims[k:, 13] = 0.5 * cyl[:, 8]
        prims[k:, 15] = np.hypot(cyl[:, 7], 0.5 * cyl[:, 8])
        kind[k:] = 1
    R = np.abs(prims[:, 3:12].reshape(-1, 3, 3))
    prims[: len(cub), 16:19] = np.einsum("pij,pj->pi", R[: len(cub)], prims[: len(cub), 12:15])
    if len(cyl):
        # A disc of radius r normal to axis a spans r * sqrt(1 - a_i^2) along world axis i.
        axis = R[len(cub) :, :, 2]
        prims[len(cub) :, 16:19] = axis * prims[len(cub) :, 13:14] + prims[len(cub) :, 12:13] * np.sqrt(
            np.clip(1.0 - axis**2, 0.0, 1.0)
        )
    return prims, kind


# The broad phase's grid: 10 cm cells over a box that holds every link's bounding-sphere centre at every
# configuration (a centre outside it is tested against every primitive, so the box only has to be typical).
_GRID_LOW = (-1.2, -1.2, -0.9)
_GRID_CELL = 0.1
_GRID_DIMS = (24, 24, 25)


@_jit
def _prim_cells(prims, i, reach, grid, grid_dims, cells):
    """Writes to `cells` the grid cells from which a link bound of radius <= `reach` − margin can pass the scene
    test's sphere and box tests against primitive i; returns their count."""
    h = grid[3]
    slack = 1e-9  # rounding of the cell index
    half = np.empty(3)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for a in range(3):
        half[a] = prims[i, 16 + a] + reach + 0.5 * h + slack
        lo[a] = max(0, math.floor((prims[i, a] - half[a] - grid[a]) / h))
        hi[a] = min(grid_dims[a] - 1, math.floor((prims[i, a] + half[a] - grid[a]) / h))
    sphere = prims[i, 15] + reach + 0.5 * math.sqrt(3.0) * h + slack
    n = 0
    for ix in range(lo[0], hi[0] + 1):
        for iy in range(lo[1], hi[1] + 1):
            for iz in range(lo[2], hi[2] + 1):
                dx = grid[0] + (ix + 0.5) * h - prims[i, 0]
                dy = grid[1] + (iy + 0.5) * h - prims[i, 1]
                dz = grid[2] + (iz + 0.5) * h - prims[i, 2]
                box = abs(dx) <= half[0] and abs(dy) <= half[1] and abs(dz) <= half[2]
                if box and dx * dx + dy * dy + dz * dz <= sphere * sphere:
                    cells[n] = (ix * grid_dims[1] + iy) * grid_dims[2] + iz
                    n += 1
    return n


@_jit
def _build_grid(prims, reach, grid, grid_dims):
    """Per cell, the primitives (ascending) that a link's bounding sphere of radius <= `reach` − margin centred
    in the cell can pass `_scene_hit`'s sphere and box tests against; the last list holds every primitive.

    Conservative by construction: the centre is within h/2 per axis and h·√3/2 of its cell's centre, so a
    primitive that passes both tests from some point of the cell passes them, widened by those, from the
    cell's centre. The lists skip only primitives those tests would skip, and the verdicts do not change.
    """
    n_cells = grid_dims[0] * grid_dims[1] * grid_dims[2]
    cells = np.empty(n_cells, dtype=np.int64)
    cell_start = np.zeros(n_cells + 2, dtype=np.int64)
    for i in range(prims.shape[0]):
        n = _prim_cells(prims, i, reach, grid, grid_dims, cells)
        for k in range(n):
            cell_start[cells[k] + 1] += 1
    cell_start[1 : n_cells + 1] = np.cumsum(cell_start[1 : n_cells + 1])
    cell_start[n_cells + 1] = cell_start[n_cells] + prims.shape[0]
    cell_prims = np.empty(cell_start[n_cells + 1], dtype=np.int64)
    fill = cell_start[:n_cells].copy()
    for i in range(prims.shape[0]):
        n = _prim_cells(prims, i, reach, grid, grid_dims, cells)
        for k in range(n):
            cell_prims[fill[cells[k]]] = i
            fill[cells[k]] += 1
    cell_prims[cell_start[n_cells] :] = np.arange(prims.shape[0])
    return cell_start, cell_prims


# Self-collision tables (`_self_tables`): node spacing (rad) of a two-joint table, kept for lookups, and of the
# three-joint grid that only has to show a link pair apart at every configuration. The band of doubt is about
# half a step times the moving link's reach: ~4 mm for the table, ~3 cm for the grid.
_SELF_TABLE_STEP = 0.02
_SELF_PROOF_STEP = 0.1
_SELF_FREE = -2  # pair_groups[g, 4]: apart at every configuration within the joint limits


@_jit
def _fill_self_table(
    joints,
    lows,
    steps,
    counts,
    groups,
    kin_parent,
    kin_origin,
    kin_joint,
    frame_of_link,
    spheres,
    pair_groups,
    pair_list,
    out,
):
    """`out (prod(counts),)`, row-major over the node grid of `joints` (angle k of node i: lows[k] + i_k
    steps[k]): the least separation (centre distance minus radii, m) over the sphere pairs of the pair groups
    `groups`. The other joints stay at 0: they move both links of each pair together."""
    q = np.zeros(kin_joint.max() + 1)
    T = np.empty((kin_parent.shape[0], 3, 4))
    for node in range(out.shape[0]):
        rest = node
        for k in range(joints.shape[0] - 1, -1, -1):
            q[joints[k]] = lows[k] + (rest % counts[k]) * steps[k]
            rest //= counts[k]
        _fk(q, kin_parent, kin_origin, kin_joint, T)
        d = np.inf
        for g in groups:
            fa = frame_of_link[pair_groups[g, 0]]
            fb = frame_of_link[pair_groups[g, 1]]
            for k in range(pair_groups[g, 2], pair_groups[g, 3]):
                i = pair_list[k, 0]
                j = pair_list[k, 1]
                xa, ya, za = _apply(T, fa, spheres[i, 0], spheres[i, 1], spheres[i, 2])
                xb, yb, zb = _apply(T, fb, spheres[j, 0], spheres[j, 1], spheres[j, 2])
                gap = math.sqrt((xa - xb) ** 2 + (ya - yb) ** 2 + (za - zb) ** 2) - spheres[i, 3] - spheres[j, 3]
                d = min(d, gap)
        out[node] = d


def _chain_joints(kin_parent: np.ndarray, kin_joint: np.ndarray, f_from: int, f_to: int) -> list[int]:
    """The frames of the revolute joints between frame `f_from` and its descendant `f_to`, proximal first."""
    frames = []
    f = f_to
    while f != f_from:
        if kin_joint[f] >= 0:
            frames.append(f)
        f = kin_parent[f]
    return frames[::-1]


def _reaches(T: np.ndarray, frames: list[int], centres: np.ndarray) -> np.ndarray:
    """Per joint of the chain `frames` (proximal first), a distance from its axis that no configuration lets a
    point of `centres (N, 3)` exceed, the points being rigid after the last joint (all at the pose `T`).

    Joint k's axis passes through its frame's origin o_k along the frame's z. dist(p, axis_m) does not change
    with the angles; for k < m, dist(p, axis_k) <= |p - o_m| + sum over k < l < m of |o_{l+1} - o_l| +
    dist(o_{k+1}, axis_k), a sum of terms that no angle changes."""
    o = [T[f, :, 3] for f in frames]
    axis = [T[f, :, 2] for f in frames]
    m = len(frames)
    reach = np.empty(m)
    reach[m - 1] = _axis_distance(centres, o[m - 1], axis[m - 1]).max()
    tail = np.linalg.norm(centres - o[m - 1], axis=1).max()
    for k in range(m - 2, -1, -1):
        reach[k] = tail + _axis_distance(o[k + 1][None], o[k], axis[k])[0]
        tail += np.linalg.norm(o[k + 1] - o[k])
    return reach


def _self_tables(r: _RobotArrays) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact shortcuts for the link pairs whose relative pose depends on two or three joints only: the
    forearm (link5) against the flange, hand and fingers, each link against the ones two and three further on.

    Their least sphere-pair separation is evaluated on a grid of those angles over the joint limits. Moving joint
    k by δ moves a sphere of the distal link by at most δ·ρ_k (`_reaches`), so at any q the separation is within
    band = sum_k h_k ρ_k / 2 of the nearest node's. A pair group whose every node is beyond the band is apart
    within the joint limits (`_SELF_FREE`: skipped there, tested outside them). A two-joint group that is not is
    kept as a table that decides a query exactly wherever the nearest node is beyond ±band, and the pairs are
    tested within it. Returns `(group code (G,): table index, -1 none or _SELF_FREE; index (T, 5) int64;
    grid (T, 5) float64; values float32)`, the layout `_self_table_verdict` reads.
    """
    lower, upper = JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER
    by_joints: dict[tuple[int, ...], list[int]] = {}
    for g, (la, lb) in enumerate(r.pair_groups[:, :2]):
        frames = _chain_joints(r.kin_parent, r.kin_joint, r.frame_of_link[la], r.frame_of_link[lb])
        if len(frames) in (2, 3):
            by_joints.setdefault(tuple(frames), []).append(g)
    code = np.full(len(r.pair_groups), -1, dtype=np.int64)
    index, grid, values = [], [], []
    T = np.empty((len(r.kin_parent), 3, 4))
    _fk(np.zeros(DOF), r.kin_parent, r.kin_origin, r.kin_joint, T)
    for frames, groups in by_joints.items():
        joints = np.array([r.kin_joint[f] for f in frames], dtype=np.int64)
        step = _SELF_TABLE_STEP if len(frames) == 2 else _SELF_PROOF_STEP
        counts = np.ceil((upper[joints] - lower[joints]) / step).astype(np.int64) + 1
        steps = (upper[joints] - lower[joints]) / (counts - 1)
        kept, tables, bands = [], [], []
        for g in groups:
            lb = int(r.pair_groups[g, 1])
            centres = _place(T[r.frame_of_link[lb]], r.spheres[r.link_start[lb] : r.link_start[lb + 1], :3])
            band = 0.5 * float(steps @ _reaches(T, list(frames), centres)) + 1e-6
            table = np.empty(int(counts.prod()))
            _fill_self_table(
                joints,
                lower[joints],
                steps,
                counts,
                np.array([g], dtype=np.int64),
                r.kin_parent,
                r.kin_origin,
                r.kin_joint,
                r.frame_of_link,
                r.spheres,
                r.pair_groups,
                r.pair_list,
                table,
            )
            if table.min() > band:
                code[g] = _SELF_FREE
            elif len(frames) == 2:
                kept.append(g)
                tables.append(table)
                bands.append(band)
        if kept:  # one table for the groups on these two joints: their least separation, the widest band
            code[kept] = len(index)
            index.append([*joints, *counts, sum(len(v) for v in values)])
            grid.append([*lower[joints], *(1.0 / steps), max(bands)])
            values.append(np.min(tables, axis=0).astype(np.float32))
    return (
        code,
        np.array(index, dtype=np.int64).reshape(-1, 5),
        np.array(grid, dtype=np.float64).reshape(-1, 5),
        np.concatenate(values) if values else np.zeros(0, dtype=np.float32),
    )


def _place(T_base_frame: np.ndarray, points_frame: np.ndarray) -> np.ndarray:
    return points_frame @ T_base_frame[:, :3].T + T_base_frame[:, 3]


def _axis_distance(points: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Distances of `points (N, 3)` from the line through `origin` along the unit `axis`."""
    d = points - origin
    return np.linalg.norm(d - np.outer(d @ axis, axis), axis=1)


def _bounds(centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """`[x, y, z, r]` of `robot.spheres.bounding_sphere`, the row layout of the checker's bound arrays."""
    centre, radius = bounding_sphere(centers, radii)
    return np.array([*centre, radius])


class _RobotArrays:
    """The robot half of the checker's arrays (shared by all checkers of one scene set)."""

    _instances: dict[int, _RobotArrays] = {}
    # `_self_tables` of the self set (~0.6 s to build): the same for every scene set, so built once.
    _shared_self_tables: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def __init__(self, scene: SphereSet) -> None:
        m = sphere_model()
        self.kin_parent, self.kin_origin, self.kin_joint, self.frame_of_link = _kinematic_arrays()
        n_links = len(GEOMETRY_LINKS)
        # Scene set, reordered cluster by cluster: clusters[c] = [x, y, z, bound, first sphere, end].
        self.scene_set = scene  # held, so that the `id` keying `_instances` stays this set's
        groups = cluster_spheres(scene)
        order = np.argsort(groups.labels, kind="stable")
        counts = np.bincount(groups.labels, minlength=len(groups.radii))
        ends = np.cumsum(counts)
        self.scene = np.concatenate([scene.centers[order], scene.radii[order, None]], axis=1)
        self.clusters = np.concatenate(
            [groups.centers, groups.radii[:, None], (ends - counts)[:, None], ends[:, None]], axis=1
        ).astype(np.float64)
        self.link_clusters = np.searchsorted(groups.link_ids, np.arange(n_links + 1)).astype(np.int64)
        self.link_bounds = np.zeros((n_links, 4))
        for link in range(n_links):
            mine = scene.link_ids == link
            if mine.any():
                self.link_bounds[link] = _bounds(scene.centers[mine], scene.radii[mine])
        self.check_order = np.array(_CHECK_ORDER, dtype=np.int64)

        own = m.self_set
        self.spheres = np.concatenate([own.centers, own.radii[:, None]], axis=1)
        self.link_start = np.searchsorted(own.link_ids, np.arange(n_links + 1)).astype(np.int64)
        self.self_bounds = np.zeros((n_links, 4))
        for link in range(n_links):
            if self.link_start[link] < self.link_start[link + 1]:
                sl = slice(self.link_start[link], self.link_start[link + 1])
                self.self_bounds[link] = _bounds(own.centers[sl], own.radii[sl])
        pairs = m.self_pairs[np.lexsort((m.self_pairs[:, 1], m.self_pairs[:, 0]))]
        link_pair = np.stack([own.link_ids[pairs[:, 0]], own.link_ids[pairs[:, 1]]], axis=1)
        # Link pairs from the distal end first: the forearm (link5) against the flange and hand collides in
        # about a third of all random configurations, so those come first and colliding configurations exit early.
        order = np.lexsort((link_pair[:, 1], -link_pair[:, 0]))
        self.pair_list = np.ascontiguousarray(pairs[order])
        link_pair = link_pair[order]
        groups = []
        start = 0
        for k in range(1, len(link_pair) + 1):
            if k == len(link_pair) or (link_pair[k] != link_pair[start]).any():
                groups.append((link_pair[start, 0], link_pair[start, 1], start, k))
                start = k
        self.pair_groups = np.array(groups, dtype=np.int64).reshape(-1, 4)
        # run_end[k]: the end of the run of pairs k belongs to (same group, same first sphere).
        self.run_end = np.empty(len(self.pair_list), dtype=np.int64)
        for _, _, a, b in groups:
            for k in range(b - 1, a - 1, -1):
                same = k + 1 < b and self.pair_list[k + 1, 0] == self.pair_list[k, 0]
                self.run_end[k] = self.run_end[k + 1] if same else k + 1
        if _RobotArrays._shared_self_tables is None:
            _RobotArrays._shared_self_tables = _self_tables(self)
        code, self.self_table_index, self.self_table_grid, self.self_table = _RobotArrays._shared_self_tables
        # pair_groups[g] = [first link, second link, first pair, end, separation table, -1 or _SELF_FREE]
        self.pair_groups = np.concatenate([self.pair_groups, code[:, None]], axis=1)
        self.joint_limits = np.stack([JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER]).astype(np.float64)

    @classmethod
    def get(cls, scene: SphereSet | None = None) -> _RobotArrays:
        scene = sphere_model().scene if scene is None else scene
        if id(scene) not in cls._instances:
            cls._instances[id(scene)] = cls(scene)
        return cls._instances[id(scene)]


class PlannerCollisionChecker:
    """Validity of Panda configurations in one fixed scene: sphere model against primitives, plus self-collision.

    Args:
        cuboids: `(K, 10)` scene rows (zero rows are padding), base frame.
        cylinders: `(M, 9)` scene rows.
        margin: a configuration is invalid when a sphere is closer than this to an obstacle (m); the expert
            uses 0.005, the conservative DAgger expert 0.02.
        self_collision: also reject self-colliding configurations.
        scene_spheres: another sphere set for the scene test (benchmarks measure a former model beside the
            shipped one); default the shipped scene set.
    """

    def __init__(
        self,
        cuboids: np.ndarray,
        cylinders: np.ndarray,
        margin: float = 0.0,
        self_collision: bool = True,
        scene_spheres: SphereSet | None = None,
    ):
        cuboids = check_array("cuboids", cuboids, (None, CUBOID_DIM))
        cylinders = check_array("cylinders", cylinders, (None, CYLINDER_DIM))
        validate_scene_arrays(cuboids, cylinders)
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"`margin` must be a finite non-negative distance in m, got {margin}")
        self.margin = float(margin)
        self._scene = (cuboids, cylinders, self_collision, scene_spheres)
        self._robot = _RobotArrays.get(scene_spheres)
        self._prims, self._kind = pack_primitives(cuboids, cylinders)
        r = self._robot
        grid = np.array([*_GRID_LOW, _GRID_CELL, 1.0 / _GRID_CELL])
        grid_dims = np.array(_GRID_DIMS, dtype=np.int64)
        reach = float(r.link_bounds[r.check_order, 3].max()) + self.margin
        cell_start, cell_prims = _build_grid(self._prims, reach, grid, grid_dims)
        pair_groups = r.pair_groups if self_collision else r.pair_groups[:0]
        self._args = (
            r.kin_parent,
            r.kin_origin,
            r.kin_joint,
            r.frame_of_link,
            r.scene,
            r.clusters,
            r.link_clusters,
            r.link_bounds,
            r.check_order,
            self._prims,
            self._kind,
            self.margin,
            grid,
            grid_dims,
            cell_start,
            cell_prims,
            r.spheres,
            r.link_start,
            r.self_bounds,
            pair_groups,
            r.pair_list,
            r.run_end,
            r.self_table_index,
            r.self_table_grid,
            r.self_table,
            r.joint_limits,
        )
        self._T = np.empty((len(r.kin_parent), 3, 4))
        self._world = np.empty((len(r.spheres) + len(r.frame_of_link), 3))

    @property
    def scene(self) -> tuple[np.ndarray, np.ndarray]:
        """The scene's `(cuboids (K, 10), cylinders (M, 9))` rows, as given."""
        return self._scene[0], self._scene[1]

    def with_margin(self, margin: float) -> PlannerCollisionChecker:
        """The same scene and model at another margin (m)."""
        cuboids, cylinders, self_collision, scene_spheres = self._scene
        return PlannerCollisionChecker(cuboids, cylinders, margin, self_collision, scene_spheres)

    @staticmethod
    def _raise_nonfinite(name: str) -> None:
        raise ValueError(f"`{name}` contains non-finite values (NaN or inf)")

    def is_valid(self, q: np.ndarray) -> bool:
        """One configuration `(7,)` (rad): True if collision-free."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        if q.shape != (DOF,):
            raise ValueError(f"`q` must have shape (7,), got {q.shape}")
        r = _config_valid(q, *self._args, self._T, self._world)
        if r < 0:
            self._raise_nonfinite("q")
        return r == 1

    def valid_batch(self, qs: np.ndarray) -> np.ndarray:
        """Configurations `(N, 7)` -> `(N,)` bool, True where collision-free."""
        qs = check_array("qs", qs, (None, DOF))
        out = np.empty(len(qs), dtype=np.int64)
        _batch_valid(qs, *self._args, out)
        return out == 1

    def motion_valid(self, q0: np.ndarray, q1: np.ndarray, resolution: float = 0.01) -> bool:
        """The joint-space segment q0 -> q1, checked every `resolution` rad (max over joints), q0 excluded."""
        q0 = np.ascontiguousarray(q0, dtype=np.float64)
        q1 = np.ascontiguousarray(q1, dtype=np.float64)
        if q0.shape != (DOF,) or q1.shape != (DOF,):
            raise ValueError(f"`q0` and `q1` must have shape (7,), got {q0.shape} and {q1.shape}")
        if not (resolution > 0 and math.isfinite(resolution)):
            raise ValueError(f"`resolution` must be a positive number of rad, got {resolution}")
        if not np.isfinite(q0).all():
            self._raise_nonfinite("q0")
        r = _motion_valid(q0, q1, float(resolution), *self._args)
        if r < 0:
            self._raise_nonfinite("q1")
        return r == 1

    def edge_checks(self, q0: np.ndarray, q1: np.ndarray, segments: int) -> tuple[bool, int]:
        """The segment q0 -> q1 cut into `segments`, checked in the order of OMPL's discrete motion validator
        (end state first, then bisection): (valid, states checked). The planner's edge test, in one call."""
        if q0.shape != (DOF,) or q1.shape != (DOF,) or q0.dtype != np.float64 or q1.dtype != np.float64:
            raise ValueError(f"`q0` and `q1` must be float64 arrays of shape (7,), got {q0.shape} and {q1.shape}")
        r, checks = _edge_bisection(q0, q1, int(segments), *self._args)
        if r < 0:
            self._raise_nonfinite("q0" if not np.isfinite(q0).all() else "q1")
        return r == 1, checks


def sphere_centers_numpy(q: np.ndarray, which: str = "scene") -> np.ndarray:
    """Centres `(S, 3)` of a sphere set at one configuration, by the compiled kinematics (tests and tools)."""
    r = _RobotArrays.get()
    q = check_array("q", q, (DOF,))
    T = np.empty((len(r.kin_parent), 3, 4))
    _fk(q, r.kin_parent, r.kin_origin, r.kin_joint, T)
    m = sphere_model().sphere_set(which)
    frames = r.frame_of_link[m.link_ids]
    return np.einsum("sij,sj->si", T[frames, :, :3], m.centers) + T[frames, :, 3]
