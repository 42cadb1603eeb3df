"""Scenes and planning problems shared by every family: the data types, target poses, IK-backed sampling.

A family (cubby, merged cubby, dresser, tabletop) samples a `Scene` of boxes and cylinders and candidate
target poses in it; `sample_problems` turns those into `Problem`s of the three types of the papers:
task-oriented (from one target's IK solution to another target), neutral start (from a random neutral pose)
and neutral goal (from a target's solution back to a neutral pose). Targets count only if some IK solution
is collision-free at the expert's margin. Everything draws from a `numpy.random.Generator`, so the same seed
gives the same scenes and problems on any machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from lerobot_avoid_everything.geometry.scene import Cuboid, Cylinder, pack_scene
from lerobot_avoid_everything.robot import constants as C

PROBLEM_TYPES = ("task-oriented", "neutral-start", "neutral-goal")
MAX_PRIMITIVES = 40  # scenes with this many primitives or more are rejected (FACTS §5)


@dataclass
class Scene:
    family: str
    cuboids: list[Cuboid]
    cylinders: list[Cylinder] = field(default_factory=list)
    params: dict = field(default_factory=dict)

    @property
    def num_primitives(self) -> int:
        return len(self.cuboids) + len(self.cylinders)

    def arrays(self, max_cuboids: int | None = None, max_cylinders: int | None = None):
        return pack_scene(self.cuboids, self.cylinders, max_cuboids, max_cylinders)


@dataclass
class Problem:
    problem_type: str
    start: np.ndarray  # (7,) rad
    target_pose: np.ndarray  # (7,) right_gripper xyz + quaternion wxyz, base frame
    goals: np.ndarray  # (G, 7) collision-free joint configurations reaching the target


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    from lerobot_avoid_everything.geometry.transforms import matrix_to_quaternion

    return matrix_to_quaternion(torch.as_tensor(R, dtype=torch.float64)).numpy()


def pose_to_vector(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, 3], quaternion_from_matrix(T[:3, :3])])


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def rotate_z(points: np.ndarray, yaw: float, pivot: np.ndarray) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return (np.asarray(points) - pivot) @ R.T + pivot


def floor_slab() -> Cuboid:
    """The floor under the robot (Avoid Everything's cubby addition): the reference's 2 x 2 x 0.0045 m slab,
    top at z = 0. A wider slab only adds obstacle points out of the arm's reach (FACTS §5)."""
    return Cuboid((0.0, 0.0, -FLOOR_THICKNESS / 2), (2.0, 2.0, FLOOR_THICKNESS))


FLOOR_THICKNESS = 0.0045  # m


# Problems live inside the expert's joint range (appendix B) so that it can plan them.
RANGE_LOWER, RANGE_UPPER = C.joint_range(C.PLANNING_RANGE_FRACTION)


def neutral_sample(rng: np.random.Generator) -> np.ndarray:
    """A random "neutral" configuration: the neutral pose plus U(0, 0.25) per joint, inside the 95 % range."""
    q = C.NEUTRAL_CONFIG + rng.uniform(0.0, 0.25, C.DOF)
    return np.clip(q, RANGE_LOWER, RANGE_UPPER)


def valid_ik(T: np.ndarray, checker, max_solutions: int = 8) -> np.ndarray:
    """Collision-free IK solutions `(S, 7)` of one target pose inside the 95 % joint range, nearest neutral first."""
    from lerobot_avoid_everything.task import planning_range_ik

    solutions = planning_range_ik(T, num_q7_samples=16)
    if len(solutions) == 0:
        return solutions
    ok = checker.valid_batch(solutions)
    return solutions[ok][:max_solutions]


def target_goals(target_pose: np.ndarray, checker, max_solutions: int = 8) -> np.ndarray:
    """`valid_ik` of a target given as a pose `(7,)` (xyz + wxyz): the goal configurations a planner is given."""
    from lerobot_avoid_everything.geometry.transforms import pose_to_matrix

    T = pose_to_matrix(torch.as_tensor(np.asarray(target_pose), dtype=torch.float64)).numpy()
    return valid_ik(T, checker, max_solutions)


def _reachable(target_groups: list[list[np.ndarray]], checker) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Per group, the targets with a collision-free IK solution, each with its solutions."""
    reachable = []
    for group in target_groups:
        found = []
        for T in group:
            sols = valid_ik(T, checker)
            if len(sols):
                found.append((T, sols))
        reachable.append(found)
    return reachable


def _sample_problem(kind: str, nonempty: list, rng: np.random.Generator, checker, distinct_groups: bool):
    """One problem of `kind` between the reachable targets, or None when this draw gives none."""
    if kind == "task-oriented":
        if distinct_groups and len(nonempty) < 2:
            return None
        ga, gb = rng.choice(len(nonempty), 2, replace=False) if distinct_groups else rng.integers(len(nonempty), size=2)
        (Ta, sa), (Tb, sb) = (
            nonempty[ga][rng.integers(len(nonempty[ga]))],
            nonempty[gb][rng.integers(len(nonempty[gb]))],
        )
        if Ta is Tb:
            return None
        return Problem(kind, sa[0], pose_to_vector(Tb), sb)
    if kind == "neutral-start":
        start = neutral_sample(rng)
        if not checker.is_valid(start):
            return None
        g = nonempty[rng.integers(len(nonempty))]
        T, sols = g[rng.integers(len(g))]
        return Problem(kind, start, pose_to_vector(T), sols)
    goal = neutral_sample(rng)
    if not checker.is_valid(goal):
        return None
    g = nonempty[rng.integers(len(nonempty))]
    _, sols = g[rng.integers(len(g))]
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    T_goal = frame_pose(torch.as_tensor(goal)[None])[0].numpy()
    return Problem(kind, sols[0], pose_to_vector(T_goal), goal[None])


def sample_problems(
    target_groups: list[list[np.ndarray]],
    rng: np.random.Generator,
    num_problems: int,
    checker,
    problem_types: tuple[str, ...] = PROBLEM_TYPES,
    distinct_groups: bool = True,
) -> list[Problem]:
    """Problems between reachable targets of a scene.

    `target_groups` holds candidate 4x4 target poses per region (e.g. per cubby pocket); a task-oriented problem
    goes between two regions when `distinct_groups` (cubby: start and goal in different pockets).
    """
    for t in problem_types:
        if t not in PROBLEM_TYPES:
            raise ValueError(f"problem type {t!r} is not one of {PROBLEM_TYPES}")
    nonempty = [g for g in _reachable(target_groups, checker) if g]
    if not nonempty:
        return []
    problems: list[Problem] = []
    attempts = 0
    while len(problems) < num_problems and attempts < 20 * num_problems:
        attempts += 1
        kind = problem_types[int(rng.integers(len(problem_types)))]
        problem = _sample_problem(kind, nonempty, rng, checker, distinct_groups)
        if problem is not None:
            problems.append(problem)
    return problems
