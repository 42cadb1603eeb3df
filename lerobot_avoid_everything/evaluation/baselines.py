"""The classical baselines of the paper, on the same problems as the policy (FACTS §7):

- `expert_plan`: the data expert (sim-expert planner, smoothing, timing) on the true scene: an oracle, planning
  to the goal configuration the data's expert plans to (`task.choose_goal` on the true scene);
- `octomap_rrtconnect_plan`: the paper's classical pipeline on a partial observation: an OctoMap (pyoctomap,
  5 mm) built from the depth camera's points with rays from the camera, RRTConnect (5 s) against it with the
  robot's collision spheres, goals by IK checked against the map; the plan is then executed and judged on the
  true scene by the runner, so it collides wherever the map missed an obstacle.
"""

from __future__ import annotations

import numpy as np

from lerobot_avoid_everything.collision.occupancy import OccupancyChecker
from lerobot_avoid_everything.expert.planner import ExpertConfig, ExpertResult, solve
from lerobot_avoid_everything.scenes.base import target_goals
from lerobot_avoid_everything.sim.env import EpisodeProblem


def octomap_voxels(points: np.ndarray, sensor_origin: np.ndarray, resolution: float = 0.005) -> np.ndarray:
    """Centres `(V, 3)` of the occupied leaves of an OctoMap built from one scan (rays from `sensor_origin`)."""
    import pyoctomap

    tree = pyoctomap.OcTree(resolution)
    tree.insertPointCloud(
        np.asarray(points, dtype=np.float64), np.asarray(sensor_origin, dtype=np.float64), discretize=True
    )
    occupied = [leaf.getCoordinate() for leaf in tree.begin_leafs() if tree.isNodeOccupied(leaf)]
    return np.asarray(occupied, dtype=np.float64).reshape(-1, 3)


def _plan(problem: EpisodeProblem, checker, cfg: ExpertConfig, seed: int, goals: np.ndarray | None = None):
    if goals is None:
        goals = target_goals(problem.target, checker)
    if len(goals) == 0:
        return ExpertResult(False, "no_collision_free_ik", None, 0.0, 0.0)
    return solve(checker, problem.start, goals, cfg, np.random.default_rng(seed))


def expert_plan(problem: EpisodeProblem, cfg: ExpertConfig | None = None, seed: int = 0) -> ExpertResult:
    """The data expert on the true scene, to the problem's goal configuration (its own, or the rule's)."""
    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
    from lerobot_avoid_everything.task import NoAdmissibleGoalError, choose_goal, observed_checker

    cfg = cfg or ExpertConfig()
    goal = problem.goal
    if goal is None:
        try:
            goal = choose_goal(problem.target, problem.start, observed_checker(problem.cuboids, problem.cylinders))
        except NoAdmissibleGoalError:
            return ExpertResult(False, "no_admissible_goal", None, 0.0, 0.0)
    checker = PlannerCollisionChecker(problem.cuboids, problem.cylinders, margin=cfg.margin)
    return _plan(problem, checker, cfg, seed, np.asarray(goal, dtype=np.float64)[None])


def octomap_rrtconnect_plan(
    problem: EpisodeProblem,
    points: np.ndarray,
    sensor_origin: np.ndarray,
    resolution: float = 0.005,
    time_limit: float = 5.0,
    seed: int = 0,
) -> ExpertResult:
    """RRTConnect against an OctoMap of the camera's points (the paper's classical pipeline), to any of the
    target's IK solutions that are clear in the map (a planner needs no single goal)."""
    checker = OccupancyChecker(octomap_voxels(points, sensor_origin, resolution), resolution)
    cfg = ExpertConfig(planner="rrtconnect", time_limit=time_limit, check_budget=None, margin=0.0, seed=seed)
    return _plan(problem, checker, cfg, seed)
