"""The four scene families of the papers with the parameter ranges of shared/reference/FACTS.md §5.

- `cubby`: a two-by-two shelf in front of the robot on a floor slab (Avoid Everything), grasp targets inside
  a pocket, approach horizontal within ±π/4, gripper x axis down; start and goal in different pockets.
- `merged_cubby` (MπNets): the same shelf with the middle shelf and/or the centre wall removed.
- `dresser` (MπNets): a dresser split recursively into drawers, some pulled open; top-down grasps into them.
- `tabletop`: a table with 3–14 boxes and cylinders, grasps pointing into the lower hemisphere near the
  table or on top of objects; neutral configurations as starts and goals.
Each family returns a `Scene` and candidate target poses grouped by region.
"""

from __future__ import annotations

import math

import numpy as np

from lerobot_avoid_everything.geometry.scene import Cuboid, Cylinder
from lerobot_avoid_everything.geometry.transforms import pose_from_axes
from lerobot_avoid_everything.scenes.base import (
    MAX_PRIMITIVES,
    Scene,
    floor_slab,
    rotate_z,
    yaw_quaternion,
)

_DOWN = np.array([0.0, 0.0, -1.0])


def _pm(rng: np.random.Generator, centre: float, spread: float) -> float:
    return float(rng.uniform(centre - spread, centre + spread))


# ----------------------------------------------------------------------------------------------- cubby
def _cubby_params(rng: np.random.Generator) -> dict:
    front = _pm(rng, 0.55, 0.1)
    return {
        "left": _pm(rng, 0.7, 0.1),
        "right": _pm(rng, -0.7, 0.1),
        "bottom": _pm(rng, 0.2, 0.1),
        "front": front,
        "back": front + _pm(rng, 0.35, 0.2),
        "top": _pm(rng, 0.7, 0.1),
        "middle": _pm(rng, 0.45, 0.1),
        "wall_y": _pm(rng, 0.0, 0.1),
        "thickness": _pm(rng, 0.02, 0.01),
        "yaw": _pm(rng, 0.0, math.pi / 18),
    }


def _cubby(p: dict, shelf: bool, wall: bool) -> Scene:
    t = p["thickness"]
    # Keep the middle shelf strictly between bottom and top.
    p["middle"] = float(np.clip(p["middle"], p["bottom"] + 0.12, p["top"] - 0.12))
    x0, x1, y0, y1, z0, z1 = p["front"], p["back"], p["right"], p["left"], p["bottom"], p["top"]
    cx, cy, depth, width, height = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, z1 - z0
    boards = [
        ((cx, cy, z0), (depth, width, t)),  # bottom
        ((cx, cy, z1), (depth, width, t)),  # top
        ((cx, y1, (z0 + z1) / 2), (depth, t, height)),  # left side
        ((cx, y0, (z0 + z1) / 2), (depth, t, height)),  # right side
        ((x1, cy, (z0 + z1) / 2), (t, width, height)),  # back
    ]
    if shelf:
        boards.append(((cx, cy, p["middle"]), (depth, width, t)))
    if wall:
        boards.append(((cx, p["wall_y"], (z0 + z1) / 2), (depth, t, height)))
    pivot = np.array([cx, cy, 0.0])
    q = yaw_quaternion(p["yaw"])
    cuboids = [Cuboid(tuple(rotate_z(np.array(c), p["yaw"], pivot)), size, q) for c, size in boards]
    # Underneath the cubby, down to the floor, is solid: a plinth (it also keeps the expert out from under it).
    if z0 - t / 2 > 0.0:
        cuboids.append(
            Cuboid(
                tuple(rotate_z(np.array([cx, cy, (z0 - t / 2) / 2]), p["yaw"], pivot)), (depth, width, z0 - t / 2), q
            )
        )
    cuboids.append(floor_slab())
    return Scene("cubby", cuboids, [], dict(p, shelf=shelf, wall=wall))


def _pocket_bounds(p: dict, shelf: bool, wall: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    t = p["thickness"]
    zs = [p["bottom"], p["middle"], p["top"]] if shelf else [p["bottom"], p["top"]]
    ys = [p["right"], p["wall_y"], p["left"]] if wall else [p["right"], p["left"]]
    pockets = []
    for za, zb in zip(zs[:-1], zs[1:], strict=True):
        for ya, yb in zip(ys[:-1], ys[1:], strict=True):
            lo = np.array([p["front"], ya + t / 2, za + t / 2])
            hi = np.array([p["back"] - t / 2, yb - t / 2, zb - t / 2])
            pockets.append((lo, hi))
    return pockets


def _cubby_targets(scene: Scene, rng: np.random.Generator, per_group: int) -> list[list[np.ndarray]]:
    p = scene.params
    pivot = np.array([(p["front"] + p["back"]) / 2, (p["left"] + p["right"]) / 2, 0.0])
    groups = []
    for lo, hi in _pocket_bounds(p, p["shelf"], p["wall"]):
        targets = []
        for _ in range(per_group):
            # The gripper's reach into the pocket: its tip up to ~12 cm deep, clear of the boards by ~4 cm.
            local = np.array(
                [
                    rng.uniform(lo[0] + 0.02, min(lo[0] + 0.14, hi[0] - 0.04)),
                    rng.uniform(lo[1] + 0.05, hi[1] - 0.05),
                    rng.uniform(lo[2] + 0.04, hi[2] - 0.04),
                ]
            )
            position = rotate_z(local, p["yaw"], pivot)
            approach_yaw = p["yaw"] + rng.uniform(-math.pi / 4, math.pi / 4)
            approach = np.array([math.cos(approach_yaw), math.sin(approach_yaw), 0.0])
            targets.append(pose_from_axes(position, _DOWN, approach))
        groups.append(targets)
    return groups


def sample_cubby(rng: np.random.Generator) -> Scene:
    return _cubby(_cubby_params(rng), shelf=True, wall=True)


def sample_merged_cubby(rng: np.random.Generator) -> Scene:
    p = _cubby_params(rng)
    which = int(rng.integers(3))  # 0: no shelf, 1: no wall, 2: neither
    scene = _cubby(p, shelf=which == 1, wall=which == 0)
    scene.family = "merged_cubby"
    return scene


# ----------------------------------------------------------------------------------------------- tabletop
def sample_tabletop(rng: np.random.Generator) -> Scene:
    height = float(rng.uniform(0.0, 0.4)) if rng.uniform() < 0.65 else 0.0
    cuboids = [floor_slab()]
    table_x = (0.3, float(rng.uniform(0.8, 1.1)))
    table_y = (float(rng.uniform(-0.9, -0.5)), float(rng.uniform(0.5, 0.9)))
    if height > 0.0:
        centre = ((table_x[0] + table_x[1]) / 2, (table_y[0] + table_y[1]) / 2, height / 2)
        cuboids.append(Cuboid(centre, (table_x[1] - table_x[0], table_y[1] - table_y[0], height)))
    cylinders: list[Cylinder] = []
    placed: list[tuple[float, float, float]] = []  # (x, y, footprint radius)
    objects = []
    for _ in range(int(rng.integers(3, 15))):
        is_cylinder = rng.uniform() < 0.3
        if is_cylinder:
            r, h = float(rng.uniform(0.05, 0.15)), float(rng.uniform(0.05, 0.35))
            footprint = r
        else:
            w, d, h = float(rng.uniform(0.05, 0.15)), float(rng.uniform(0.05, 0.15)), float(rng.uniform(0.05, 0.35))
            footprint = math.hypot(w, d) / 2
        for _attempt in range(30):  # objects stand at least 5 cm apart
            x = float(rng.uniform(table_x[0] + footprint, table_x[1] - footprint))
            y = float(rng.uniform(table_y[0] + footprint, table_y[1] - footprint))
            if all(math.hypot(x - px, y - py) >= footprint + pr + 0.05 for px, py, pr in placed):
                break
        else:
            continue
        placed.append((x, y, footprint))
        if is_cylinder:
            cylinders.append(Cylinder((x, y, height + h / 2), r, h))
        else:
            yaw = float(rng.uniform(-math.pi, math.pi))
            cuboids.append(Cuboid((x, y, height + h / 2), (w, d, h), yaw_quaternion(yaw)))
        objects.append((x, y, height + h))
    return Scene(
        "tabletop",
        cuboids,
        cylinders,
        {"table_height": height, "table_x": table_x, "table_y": table_y, "object_tops": objects},
    )


def _tabletop_targets(scene: Scene, rng: np.random.Generator, per_group: int) -> list[list[np.ndarray]]:
    p = scene.params
    targets = []
    for _ in range(per_group):
        if p["object_tops"] and rng.uniform() < 0.5:
            x, y, top = p["object_tops"][int(rng.integers(len(p["object_tops"])))]
            position = np.array([x, y, top + rng.uniform(0.03, 0.1)])
        else:
            position = np.array(
                [
                    rng.uniform(p["table_x"][0] + 0.05, p["table_x"][1] - 0.05),
                    rng.uniform(p["table_y"][0] + 0.05, p["table_y"][1] - 0.05),
                    p["table_height"] + rng.uniform(0.03, 0.15),
                ]
            )
        # Approach into the lower hemisphere: within 60° of straight down.
        tilt, heading = rng.uniform(0, math.pi / 3), rng.uniform(-math.pi, math.pi)
        approach = np.array([math.sin(tilt) * math.cos(heading), math.sin(tilt) * math.sin(heading), -math.cos(tilt)])
        spin = rng.uniform(-math.pi, math.pi)
        x_axis = np.array([math.cos(spin), math.sin(spin), 0.0])
        if abs(np.dot(x_axis, approach)) > 0.95:
            x_axis = np.array([-math.sin(spin), math.cos(spin), 0.0])
        targets.append(pose_from_axes(position, x_axis, approach))
    return [targets]


# ----------------------------------------------------------------------------------------------- dresser
def _split(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, depth: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Recursively split a front rectangle (x: width, z: height) into drawer cells."""
    size = hi - lo
    if depth == 0 or (size < 0.2).all() or rng.uniform() < 0.25 * (3 - depth):
        return [(lo, hi)]
    axis = 0 if size[0] > size[1] * rng.uniform(0.7, 1.5) else 1
    if size[axis] < 0.3:
        return [(lo, hi)]
    cut = lo[axis] + size[axis] * rng.uniform(0.35, 0.65)
    hi_a, lo_b = hi.copy(), lo.copy()
    hi_a[axis], lo_b[axis] = cut, cut
    return _split(rng, lo, hi_a, depth - 1) + _split(rng, lo_b, hi, depth - 1)


DRAWER_PARTS = 5  # an open drawer: bottom, front, back and two sides


def sample_dresser(rng: np.random.Generator) -> Scene:
    width, depth, height = _pm(rng, 1.0, 0.2), _pm(rng, 0.3, 0.1), _pm(rng, 0.7, 0.15)
    centre = np.array([_pm(rng, 0.65, 0.1), _pm(rng, 0.0, 0.1), 0.0])
    yaw = _pm(rng, math.pi / 2, math.pi / 3)
    t = 0.02
    # Local frame: x along the width, +y out of the front, z up; the front faces the robot at yaw π/2.
    parts = [
        ((0, 0, height - t / 2), (width, depth, t)),
        ((0, 0, t / 2), (width, depth, t)),
        ((-width / 2 + t / 2, 0, height / 2), (t, depth, height)),
        ((width / 2 - t / 2, 0, height / 2), (t, depth, height)),
        ((0, -depth / 2 + t / 2, height / 2), (width, t, height)),
    ]
    cells = _split(rng, np.array([-width / 2 + t, t]), np.array([width / 2 - t, height - t]), depth=3)
    drawers = []
    for lo, hi in cells:
        w, h = hi[0] - lo[0] - 0.01, hi[1] - lo[1] - 0.01
        cx, cz = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
        # Open only while the parts, the floor and one more closed front stay under MAX_PRIMITIVES.
        if len(parts) + DRAWER_PARTS + 2 < MAX_PRIMITIVES and rng.uniform() < 0.6 and h > 0.08 and w > 0.35:
            dd = depth - 2 * t
            # Far enough out for the hand and wrist to clear the dresser front, still hanging in its slides.
            out = rng.uniform(min(0.18, 0.8 * dd), 0.9 * dd)
            y_front = depth / 2 + out
            yc = y_front - dd / 2
            bottom_z = cz - h / 2 + t / 2
            parts += [
                ((cx, yc, bottom_z), (w, dd, t)),
                ((cx, y_front - t / 2, cz), (w, t, h)),
                ((cx, y_front - dd + t / 2, cz), (w, t, h)),
                ((cx - w / 2 + t / 2, yc, cz), (t, dd, h)),
                ((cx + w / 2 - t / 2, yc, cz), (t, dd, h)),
            ]
            drawers.append(
                {
                    "x": (cx - w / 2 + t, cx + w / 2 - t),
                    "y": (y_front - dd + t, y_front - t),
                    "z": bottom_z + t / 2,
                    "top": cz + h / 2,
                    "outside_y": depth / 2,
                }
            )
        else:
            parts.append(((cx, depth / 2 - t / 2, cz), (w, t, h)))
    q = yaw_quaternion(yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    cuboids = [Cuboid(tuple(R @ np.array(pos) + centre), size, q) for pos, size in parts]
    cuboids.append(floor_slab())
    return Scene(
        "dresser",
        cuboids,
        [],
        {"centre": centre.tolist(), "yaw": yaw, "size": (width, depth, height), "drawers": drawers},
    )


def _dresser_targets(scene: Scene, rng: np.random.Generator, per_group: int) -> list[list[np.ndarray]]:
    p = scene.params
    c, s = math.cos(p["yaw"]), math.sin(p["yaw"])
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    centre = np.array(p["centre"])
    groups = []
    for d in p["drawers"]:
        targets = []
        for _ in range(per_group):
            # Over the pulled-out part of the drawer (outside the dresser body), a few cm above its bottom.
            y_lo = max(d["y"][0], d["outside_y"] + 0.07)  # the hand (and its spheres) clear of the front
            if y_lo >= d["y"][1] - 0.02:
                break
            local = np.array(
                [
                    rng.uniform(d["x"][0] + 0.03, d["x"][1] - 0.03),
                    rng.uniform(y_lo, d["y"][1] - 0.02),
                    d["z"] + rng.uniform(0.06, 0.14),
                ]
            )
            # The fingers open along the gripper's y axis: line it up with the drawer's longer side.
            wide_along_width = (d["x"][1] - d["x"][0]) >= (d["y"][1] - d["y"][0])
            spin = p["yaw"] + (math.pi / 2 if wide_along_width else 0.0) + rng.uniform(-0.3, 0.3)
            spin += math.pi * int(rng.integers(2))
            targets.append(pose_from_axes(R @ local + centre, np.array([math.cos(spin), math.sin(spin), 0.0]), _DOWN))
        if targets:
            groups.append(targets)
    return groups


FAMILIES = {
    "cubby": (sample_cubby, _cubby_targets, True),
    "merged_cubby": (sample_merged_cubby, _cubby_targets, True),
    "dresser": (sample_dresser, _dresser_targets, False),
    "tabletop": (sample_tabletop, _tabletop_targets, False),
}
