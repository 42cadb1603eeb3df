"""Procedural scene families and problem sampling (cubby, merged cubby, dresser, tabletop).

`sample_scene_and_problems(family, rng, num_problems, margin)` is the one entry point the data builders use.
"""

from __future__ import annotations

import numpy as np

from lerobot_avoid_everything.robot.constants import NEUTRAL_CONFIG
from lerobot_avoid_everything.scenes.base import MAX_PRIMITIVES, PROBLEM_TYPES, Problem, Scene, sample_problems
from lerobot_avoid_everything.scenes.families import FAMILIES

TARGETS_PER_REGION = 12


def sample_scene_and_problems(
    family: str,
    rng: np.random.Generator,
    num_problems: int,
    margin: float = 0.005,
    problem_types: tuple[str, ...] = PROBLEM_TYPES,
    max_tries: int = 100,
) -> tuple[Scene, list[Problem]]:
    """A scene of `family` (fewer than 40 primitives, neutral pose free) with up to `num_problems` problems."""
    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker

    if family not in FAMILIES:
        raise ValueError(f"`family` must be one of {sorted(FAMILIES)}, got {family!r}")
    sample_scene, sample_targets, distinct = FAMILIES[family]
    for _ in range(max_tries):
        scene = sample_scene(rng)
        if scene.num_primitives >= MAX_PRIMITIVES:
            continue
        cub, cyl = scene.arrays()
        checker = PlannerCollisionChecker(cub, cyl, margin=margin)
        if not checker.is_valid(NEUTRAL_CONFIG):  # the robot must fit in its own scene
            continue
        groups = sample_targets(scene, rng, TARGETS_PER_REGION)
        problems = sample_problems(groups, rng, num_problems, checker, problem_types, distinct)
        if problems:
            return scene, problems
    raise RuntimeError(f"no {family} scene with a solvable problem in {max_tries} tries")


__all__ = ["FAMILIES", "MAX_PRIMITIVES", "PROBLEM_TYPES", "Problem", "Scene", "sample_scene_and_problems"]
