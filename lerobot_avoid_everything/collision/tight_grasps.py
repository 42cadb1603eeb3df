"""A tight-grasp test set: Panda configurations a few millimetres from shelf walls, box sides and table undersides.

Random clutter rarely puts the hand where a grasp does, so a collision model can look exact there and still
refuse every grasp in a shelf. Each case here is built in three kinds of scene, each with the floor:

- `shelf`: a side grasp (approach along +x, fingers opening along y) inside a shelf compartment, brought
  toward a side wall, the top board or the bottom board;
- `box`: a top-down grasp inside an open box on a table, brought toward one of the box's four walls;
- `under_table`: a side grasp under a table top, brought up toward its underside.

The gripper's pose is solved by IK (inside the expert's planning range) and moved along the wall's normal until
the clearance of the whole robot's meshes (MuJoCo, convex hulls) to the whole scene is the case's target gap,
drawn from 5–15 mm; a case is kept when it converges there within 0.25 mm. `penetrating(case, depth)` moves the
same grasp until it overlaps the scene by `depth`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lerobot_avoid_everything.geometry.scene import Cuboid, pack_scene
from lerobot_avoid_everything.geometry.transforms import pose_from_axes
from lerobot_avoid_everything.robot.constants import PLANNING_RANGE_FRACTION, joint_range

KINDS = ("shelf", "box", "under_table")
GAP_RANGE = (0.005, 0.015)  # m, target mesh clearance
_TOLERANCE = 0.00025  # m
_ITERATIONS = 8
_FLOOR = Cuboid((0.0, 0.0, -0.00225), (2.0, 2.0, 0.0045))
_DOWN = np.array([0.0, 0.0, -1.0])
_RANGE_LOWER, _RANGE_UPPER = joint_range(PLANNING_RANGE_FRACTION)


@dataclass(frozen=True)
class TightGrasp:
    kind: str
    cuboids: np.ndarray  # (K, 10) scene rows
    cylinders: np.ndarray  # (0, 9)
    q: np.ndarray  # (7,) rad
    T_base_rightgripper: np.ndarray  # (4, 4)
    toward_wall: np.ndarray  # (3,) unit direction from the gripper to the wall it is near
    clearance: float  # m, mesh clearance of the robot to the scene at `q`


def _shelf(rng: np.random.Generator) -> tuple[list[Cuboid], np.ndarray, np.ndarray]:
    t = rng.uniform(0.015, 0.03)
    x0, depth = rng.uniform(0.45, 0.6), rng.uniform(0.3, 0.45)
    yc, width = rng.uniform(-0.2, 0.2), rng.uniform(0.22, 0.32)
    z0, height = rng.uniform(0.2, 0.45), rng.uniform(0.2, 0.28)
    xc, z1, y0, y1 = x0 + depth / 2, z0 + height, yc - width / 2, yc + width / 2
    boards = [
        Cuboid((xc, yc, z0 - t / 2), (depth, width + 2 * t, t)),
        Cuboid((xc, yc, z1 + t / 2), (depth, width + 2 * t, t)),
        Cuboid((xc, y0 - t / 2, (z0 + z1) / 2), (depth, t, height)),
        Cuboid((xc, y1 + t / 2, (z0 + z1) / 2), (depth, t, height)),
        Cuboid((x0 + depth + t / 2, yc, (z0 + z1) / 2), (t, width + 2 * t, height + 2 * t)),
        Cuboid((xc, yc, (z0 - t) / 2), (depth, width + 2 * t, z0 - t)),  # the plinth down to the floor
    ]
    toward = [np.array([0.0, -1.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), -np.array([0, 0, 1.0])]
    wall = toward[int(rng.integers(len(toward)))]
    position = np.array([x0 + rng.uniform(0.04, 0.12), yc, (z0 + z1) / 2])
    approach = np.array([math.cos(yaw := rng.uniform(-0.3, 0.3)), math.sin(yaw), 0.0])
    return boards, pose_from_axes(position, _DOWN, approach), wall


def _box(rng: np.random.Generator) -> tuple[list[Cuboid], np.ndarray, np.ndarray]:
    table_z, t = rng.uniform(0.05, 0.3), rng.uniform(0.01, 0.02)
    cx, cy = rng.uniform(0.4, 0.6), rng.uniform(-0.25, 0.25)
    sx, sy, h = rng.uniform(0.2, 0.3), rng.uniform(0.2, 0.3), rng.uniform(0.08, 0.15)
    top = table_z + t
    parts = [
        Cuboid((cx, cy, table_z / 2), (0.5, 0.7, table_z)),  # the table, a solid block to the floor
        Cuboid((cx, cy, table_z + t / 2), (sx, sy, t)),
        Cuboid((cx + sx / 2 - t / 2, cy, top + h / 2), (t, sy, h)),
        Cuboid((cx - sx / 2 + t / 2, cy, top + h / 2), (t, sy, h)),
        Cuboid((cx, cy + sy / 2 - t / 2, top + h / 2), (sx, t, h)),
        Cuboid((cx, cy - sy / 2 + t / 2, top + h / 2), (sx, t, h)),
    ]
    walls = [np.array(v, dtype=float) for v in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0))]
    wall = walls[int(rng.integers(4))]
    position = np.array([cx, cy, top + rng.uniform(0.03, 0.06)])
    yaw = rng.uniform(-math.pi / 2, math.pi / 2)
    return parts, pose_from_axes(position, np.array([math.cos(yaw), math.sin(yaw), 0.0]), _DOWN), wall


def _under_table(rng: np.random.Generator) -> tuple[list[Cuboid], np.ndarray, np.ndarray]:
    z_top, t = rng.uniform(0.35, 0.55), rng.uniform(0.025, 0.04)
    x0, depth, width = rng.uniform(0.35, 0.5), rng.uniform(0.4, 0.6), rng.uniform(0.8, 1.2)
    parts = [Cuboid((x0 + depth / 2, 0.0, z_top - t / 2), (depth, width, t))]
    position = np.array([x0 + rng.uniform(0.0, 0.1), rng.uniform(-0.2, 0.2), z_top - t - 0.06])
    yaw = rng.uniform(-0.4, 0.4)
    approach = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    x_axis = _DOWN if rng.uniform() < 0.5 else np.cross(approach, _DOWN)
    return parts, pose_from_axes(position, x_axis, approach), np.array([0.0, 0.0, 1.0])


_SCENES = {"shelf": _shelf, "box": _box, "under_table": _under_table}


def _nearest_ik(T: np.ndarray, previous: np.ndarray | None) -> np.ndarray | None:
    from lerobot_avoid_everything.robot.ik import inverse_kinematics

    (solutions,) = inverse_kinematics(T[None], num_q7_samples=16)
    # Inside the expert's planning range, so that every case is also a problem the expert may be given.
    solutions = solutions[((solutions >= _RANGE_LOWER) & (solutions <= _RANGE_UPPER)).all(axis=1)]
    if len(solutions) == 0:
        return None
    if previous is None:
        return solutions[0]
    return solutions[np.argmin(np.abs(solutions - previous).max(axis=1))]


def _place(mesh, T: np.ndarray, toward: np.ndarray, gap: float, q: np.ndarray | None):
    """Move the pose along `toward` until the robot's clearance is `gap`; (T, q, clearance) or None."""
    for _ in range(_ITERATIONS):
        q = _nearest_ik(T, q)
        if q is None:
            return None
        d = mesh.clearance(q)
        if abs(d - gap) < _TOLERANCE:
            return T, q, d
        T = T.copy()
        T[:3, 3] += toward * min(d - gap, 0.05)
    return None


def tight_grasp_set(
    count: int, seed: int = 0, kinds: tuple[str, ...] = KINDS, gaps: tuple[float, float] = GAP_RANGE
) -> list[TightGrasp]:
    """`count` cases, the kinds in turn, each at a gap (m) drawn from `gaps`, reproducible from `seed`."""
    from lerobot_avoid_everything.collision.mujoco_validation import MeshCollisions

    unknown = set(kinds) - set(KINDS)
    if unknown or not kinds:
        raise ValueError(f"`kinds` must be a non-empty subset of {KINDS}, got {kinds}")
    if not 0 < gaps[0] <= gaps[1] < 0.1:
        raise ValueError(f"`gaps` must be (low, high) with 0 < low <= high < 0.1 m, got {gaps}")
    rng = np.random.default_rng(seed)
    cases: list[TightGrasp] = []
    attempts = 0
    while len(cases) < count:
        attempts += 1
        if attempts > 50 * count + 100:
            raise RuntimeError(f"only {len(cases)} of {count} tight grasps converged in {attempts} attempts")
        kind = kinds[len(cases) % len(kinds)]
        parts, T, toward = _SCENES[kind](rng)
        cub, cyl = pack_scene([_FLOOR, *parts], [])
        placed = _place(MeshCollisions(cub, cyl, reach=0.1), T, toward, float(rng.uniform(*gaps)), None)
        if placed is not None:
            cases.append(TightGrasp(kind, cub, cyl, placed[1], placed[0], toward, placed[2]))
    return cases


def penetrating(case: TightGrasp, depth: float) -> tuple[np.ndarray, float] | None:
    """The case's grasp moved along its wall's normal until the meshes overlap the scene by `depth` (m, within
    0.25 mm): `(q, MuJoCo penetration m)`, or None where that does not converge."""
    from lerobot_avoid_everything.collision.mujoco_validation import MeshCollisions

    mesh = MeshCollisions(case.cuboids, case.cylinders, reach=0.1)
    placed = _place(mesh, case.T_base_rightgripper, case.toward_wall, -depth, case.q)
    return None if placed is None else (placed[1], -placed[2])
