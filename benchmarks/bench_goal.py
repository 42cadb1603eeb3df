"""The goal rule (`task.choose_goal`) against planning to any IK solution: `python benchmarks/bench_goal.py
[--scenes N] [--depth-problems N]`.

Rewrites the `goal` section of benchmarks/RESULTS.md with, per family and problem type, on the same problems
and expert seeds: the expert's solve rate, planning time and path length when given the up-to-8 collision-free
IK solutions of the target (the former data, `scenes.base.target_goals`) and when given the rule's one goal;
which of the 8 the any-goal expert ended at (the rule's choice or another); and, from the randomised depth
camera, how often the rule applied to the camera's cloud chooses the goal it chooses from the true primitives.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine, write_section  # noqa: E402

from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker  # noqa: E402
from lerobot_avoid_everything.expert import ExpertConfig, path_length, solve  # noqa: E402
from lerobot_avoid_everything.scenes import FAMILIES, sample_scene_and_problems  # noqa: E402
from lerobot_avoid_everything.scenes.base import PROBLEM_TYPES  # noqa: E402
from lerobot_avoid_everything.task import NoAdmissibleGoalError, choose_goal, observed_checker  # noqa: E402


def planning_rows(scenes: int, seed: int) -> list[dict]:
    cfg = ExpertConfig()
    rows = []
    for family in FAMILIES:
        for i in range(scenes):
            rng = np.random.default_rng([seed, i])
            scene, problems = sample_scene_and_problems(family, rng, 4, cfg.margin)
            cub, cyl = scene.arrays()
            checker = PlannerCollisionChecker(cub, cyl, margin=cfg.margin)
            goal_checker = observed_checker(cub, cyl)
            for k, p in enumerate(problems):
                row = {"family": family, "type": p.problem_type}
                try:
                    goal = choose_goal(p.target_pose, p.start, goal_checker)
                except NoAdmissibleGoalError:
                    goal = None
                for name, goals in (("any", p.goals), ("rule", None if goal is None else goal[None])):
                    cfg.seed = 1000 * i + k
                    t0 = time.perf_counter()
                    r = (
                        solve(checker, p.start, goals, cfg, np.random.default_rng([seed, i, k]))
                        if goals is not None
                        else None
                    )
                    row[f"{name}_s"] = time.perf_counter() - t0
                    row[f"{name}_ok"] = bool(r is not None and r.success)
                    row[f"{name}_len"] = path_length(r.trajectory) if row[f"{name}_ok"] else float("nan")
                    if name == "any" and row["any_ok"]:
                        end = r.trajectory[-1]
                        row["any_ended_at_rule"] = goal is not None and bool(np.abs(end - goal).max() < 1e-4)
                        row["any_ended_at_nearest_of_8"] = bool(
                            np.argmin(np.linalg.norm(p.goals - p.start, axis=1))
                            == np.argmin(np.abs(p.goals - end).max(axis=1))
                        )
                rows.append(row)
    return rows


def depth_agreement(problems: int, seed: int) -> dict[str, tuple[int, int, int]]:
    """Per family: (same goal from the cloud as from the primitives, the cloud's goal collides with the true
    scene at the rule's margin, problems)."""
    from lerobot_avoid_everything.sim.env import AvoidEverythingEnv, sample_problem

    out = {}
    for family in ("tabletop", "cubby"):
        same = unsafe = n = 0
        for i in range(problems):
            problem = sample_problem(family, np.random.default_rng([seed, 50_000 + i]))
            truth = choose_goal(problem.target, problem.start, observed_checker(problem.cuboids, problem.cylinders))
            env = AvoidEverythingEnv(task=family, obs_type="depth")
            try:
                env.reset(seed=i, options={"problem": problem})
            except NoAdmissibleGoalError:
                n += 1
                continue
            finally:
                env.close()
            same += bool(np.abs(env.goal - truth).max() < 1e-9)
            unsafe += not observed_checker(problem.cuboids, problem.cylinders).is_valid(env.goal)
            n += 1
        out[family] = (same, unsafe, n)
    return out


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=30, help="scenes per family (4 problems each)")
    ap.add_argument("--depth-problems", type=int, default=40)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    rows = planning_rows(args.scenes, args.seed)
    groups = defaultdict(list)
    for r in rows:
        groups[(r["family"], r["type"])].append(r)
        groups[(r["family"], "all")].append(r)
    table = [
        "| family | type | problems | solved, any of ≤ 8 goals | solved, the rule's goal | s / problem (any / rule)"
        " | path rad (any / rule, both solved) | any-goal expert ended at the rule's goal | … at the nearest of its 8 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for family in FAMILIES:
        for t in (*PROBLEM_TYPES, "all"):
            g = groups.get((family, t), [])
            if not g:
                continue
            both = [r for r in g if r["any_ok"] and r["rule_ok"]]
            solved_any = [r for r in g if r["any_ok"]]

            def pct(xs, key):
                return f"{100 * np.mean([bool(x[key]) for x in xs]):.1f} %" if xs else "–"

            table.append(
                f"| {family} | {t} | {len(g)} | {pct(g, 'any_ok')} | {pct(g, 'rule_ok')} | "
                f"{np.mean([r['any_s'] for r in g]):.2f} / {np.mean([r['rule_s'] for r in g]):.2f} | "
                + (
                    f"{np.mean([r['any_len'] for r in both]):.2f} / {np.mean([r['rule_len'] for r in both]):.2f}"
                    if both
                    else "–"
                )
                + f" | {pct(solved_any, 'any_ended_at_rule')} | {pct(solved_any, 'any_ended_at_nearest_of_8')} |"
            )
    print("\n".join(table), flush=True)
    agree = depth_agreement(args.depth_problems, args.seed)
    depth_rows = [
        "| family | problems | same goal from the cloud | cloud's goal within 5 mm of the true scene |",
        "|---|---|---|---|",
    ]
    for family, (same, unsafe, n) in agree.items():
        depth_rows.append(f"| {family} | {n} | {100 * same / n:.1f} % | {100 * unsafe / n:.1f} % |")
    print("\n".join(depth_rows), flush=True)
    write_section(
        "goal",
        f"""## The goal configuration: one rule against any of the target's IK solutions

Machine: {machine()}. Command: `python benchmarks/bench_goal.py --scenes {args.scenes} --depth-problems
{args.depth_problems}`. The data expert (BIT*, 10,000 checks, 5 mm) on the same problems and seeds, given either
the up-to-8 collision-free IK solutions of the target that earlier datasets planned to (`ob.GoalStates`) or the
one goal of `task.choose_goal` ({args.scenes} scenes x 4 problems per family). A problem whose chosen goal the
expert cannot reach is dropped from the data (kept in the records with its reason), never planned to another
solution, so the data agrees with the goal every rollout hands the policy.

{chr(10).join(table)}

The rule on the depth camera's cloud (what the policy sees there) against the rule on the true primitives, on
fresh problems through the env's randomised camera:

{chr(10).join(depth_rows)}
""",
    )


if __name__ == "__main__":
    main()
