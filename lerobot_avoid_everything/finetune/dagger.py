"""DAgger for the Mπformer (appendix H; shared/reference/FACTS.md §6).

The latest policy is rolled out from dataset states; for every rollout that collides, the expert plans from
each state leading up to the collision to the same target in the same scene (the 5 mm expert or the
conservative 2 cm one; a state inside the expert's margin is first moved out of it, and a target whose
solutions all lie inside it is entered from outside it, `expert.escape`). Its
demonstrations are written as a LeRobotDataset with the dataset builder's features, so they can be pushed and
reused, and are mixed into training. Expert calls run in worker processes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from lerobot.utils.constants import OBS_STATE

from lerobot_avoid_everything.contract import OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
from lerobot_avoid_everything.finetune.rope import PROBLEM_KEYS, rollout

EXPERTS = {"default": 0.005, "conservative": 0.02}  # collision margin, m


@dataclass
class DaggerConfig:
    expert: str = "conservative"  # "default" (5 mm margin) or "conservative" (2 cm)
    rounds: int = 1
    rollouts_per_round: int = 32
    horizon: int = 50
    # The last states before a collision relabelled; 0, the paper's choice: every state leading up to it.
    states_per_collision: int = 0
    steps_per_round: int = 200  # policy updates on the mixed data after each round
    expert_time_limit: float = 0.1
    workers: int = 2
    expert_overrides: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.expert not in EXPERTS:
            raise ValueError(f"`dagger.expert` must be one of {sorted(EXPERTS)}, got {self.expert!r}")
        for name in ("rounds", "rollouts_per_round", "horizon", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"`dagger.{name}` must be >= 1, got {getattr(self, name)}")
        if self.states_per_collision < 0:
            raise ValueError(f"`dagger.states_per_collision` must be >= 0 (0: all), got {self.states_per_collision}")


def _solve_one(job: tuple) -> tuple[np.ndarray | None, str, float, bool, bool]:
    """`(trajectory or None, reason, seconds, whether the start lay inside the margin and was left, whether the
    goal lay inside it and was entered)`. The expert plans to the problem's goal configuration, the one the
    rollout was handed (chosen once per target); a problem without one (a dataset built before goals were
    recorded) gets the rule's choice from this state (`task.choose_goal`)."""
    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
    from lerobot_avoid_everything.expert.planner import ExpertConfig, solve
    from lerobot_avoid_everything.task import NoAdmissibleGoalError, choose_goal, observed_checker

    start, target, goal, cub, cyl, expert_kw, seed = job
    t0 = time.perf_counter()
    cfg = ExpertConfig(**expert_kw)
    checker = PlannerCollisionChecker(cub, cyl, margin=cfg.margin)
    if goal is None:
        try:
            goal = choose_goal(target, start, observed_checker(cub, cyl))
        except NoAdmissibleGoalError:
            return None, "no_admissible_goal", time.perf_counter() - t0, False, False
    # A goal inside this expert's margin (the 2 cm expert near walls) is reached from outside the margin
    # (`expert.planner.solve`).
    r = solve(checker, start, np.asarray(goal, dtype=np.float64)[None], cfg, np.random.default_rng(seed))
    return r.trajectory, r.reason, time.perf_counter() - t0, r.escaped, r.approached


def relabel_jobs(policy, batch: dict[str, torch.Tensor], cfg: DaggerConfig, seed: int) -> tuple[list[tuple], dict]:
    """Roll out and list the expert queries: one per state leading up to each collision."""
    out = rollout(policy, batch, cfg.horizon)
    jobs = []
    expert_kw = {"margin": EXPERTS[cfg.expert], "time_limit": cfg.expert_time_limit, **cfg.expert_overrides}
    hit = out["collided"].nonzero()[:, 0].tolist()
    for b in hit:
        k = int(out["steps"][b])  # states 0..k-1 lead up to the colliding configuration k
        first = 0 if cfg.states_per_collision == 0 else max(0, k - cfg.states_per_collision)
        for j in range(first, k):
            jobs.append(
                (
                    out["states"][b, j].double().cpu().numpy(),
                    batch[OBS_TARGET][b].double().cpu().numpy(),
                    batch[OBS_GOAL][b].double().cpu().numpy() if OBS_GOAL in batch else None,
                    batch[OBS_SCENE_CUBOIDS][b].double().cpu().numpy(),
                    batch[OBS_SCENE_CYLINDERS][b].double().cpu().numpy(),
                    expert_kw,
                    seed + len(jobs),
                )
            )
    stats = {"rollouts": len(out["steps"]), "collided": len(hit), "reached": int(out["reached"].sum())}
    return jobs, stats


def run_expert(jobs: list[tuple], workers: int) -> tuple[list, float]:
    """Solve the queries in `workers` processes; returns the results and the summed expert seconds."""
    if workers == 1 or len(jobs) <= 1:
        results = [_solve_one(j) for j in jobs]
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers) as pool:
            results = pool.map(_solve_one, jobs, chunksize=1)
    return results, float(sum(r[2] for r in results))


def write_relabelled(root: Path, repo_id: str, jobs: list[tuple], results: list, family: str, fps: int) -> int:
    """The expert's demonstrations as a LeRobotDataset at `root` (the builder's features); returns episodes."""
    from lerobot_avoid_everything.data.writer import Episode, write_dataset

    episodes = []
    for job, (traj, *_) in zip(jobs, results, strict=True):
        if traj is None:
            continue
        _, target, goal, cub, cyl, _, _ = job
        episodes.append(
            Episode(
                trajectory=traj,
                target=target,
                goal=goal,
                cuboids=cub[np.abs(cub).sum(1) > 0],
                cylinders=cyl[np.abs(cyl).sum(1) > 0],
                task=f"{family}/dagger",
            )
        )
    if episodes:
        write_dataset(root, repo_id, episodes, fps, jobs[0][3].shape[0], jobs[0][4].shape[0], progress=False)
    return len(episodes)


def states_of(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """What a rollout from the batch's states needs: the states and their problems (target, goal, scene)."""
    return {k: batch[k] for k in (OBS_STATE, *PROBLEM_KEYS) if k in batch}
