"""Goal rules for tight spaces (issue "The network itself collides less", item 3): one goal per target, each rule
deterministic and from what is observed, judged by the data expert's single-goal solve rate and by the shipped
policy's success when the env hands it that rule's goal.

`python benchmarks/bench_goal_rules.py [--scenes 50] [--policy-problems 100]` rewrites RESULTS.md "goal_rules".

Rules (every candidate is an IK solution of the target on the 31-value q7 grid inside 95 % of the range, clear
of what is observed by 5 mm and free of self-collision, as `task.choose_goal` requires):
- `nearest`: the candidate nearest the start in joint space (`task.choose_goal(..., rule="nearest")`: the former
  default, and the rule data for imitation may plan to);
- `straight`: the nearest whose straight joint-space path from the start is clear (`task.blocked_share`),
  falling back to `nearest`;
- `least_blocked`: `task.choose_goal`'s default, the goal every fresh problem's rollout is handed: the one whose
  straight joint-space path from the start has the smallest share of states in collision (the nearest among
  equals), that is `straight` where a clear path exists, the least blocked path otherwise;
- `roomy`: the nearest clear by 2 cm (the conservative expert's margin), falling back to `nearest`.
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
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import machine, write_section  # noqa: E402

from lerobot_avoid_everything.task import (  # noqa: E402
    GOAL_MARGIN_M,
    GOAL_RULES,
    NoAdmissibleGoalError,
    blocked_share,
    choose_goal,
    goal_candidates,
)

RULES = ("nearest", "straight", "least_blocked", "roomy")
ROOMY_M = 0.02
METHODS = ("policy", "policy_guarded")


def _checker(cuboids=None, cylinders=None, cloud=None, margin: float = GOAL_MARGIN_M):
    if cloud is not None:
        from lerobot_avoid_everything.collision.occupancy import OccupancyChecker

        return OccupancyChecker(np.asarray(cloud, dtype=np.float64).reshape(-1, 3), 0.0, margin=margin)
    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker

    return PlannerCollisionChecker(np.asarray(cuboids), np.asarray(cylinders), margin=margin)


def rule_goal(rule: str, target_pose, start, observed: dict) -> np.ndarray:
    """The goal of `rule` from what is observed (`observed`: `cuboids`/`cylinders` or `cloud`)."""
    if rule in GOAL_RULES:  # the project's rules (`least_blocked`, its default, and `nearest`)
        return choose_goal(target_pose, start, _checker(**observed), rule)
    candidates = goal_candidates(np.asarray(target_pose, dtype=np.float64))
    clear = candidates[np.asarray(_checker(**observed).valid_batch(candidates), dtype=bool)] if len(candidates) else []
    if len(clear) == 0:
        raise NoAdmissibleGoalError(f"target {np.round(target_pose, 3).tolist()}: no admissible goal")
    order = np.argsort(np.linalg.norm(clear - start, axis=1), kind="stable")
    clear = clear[order]
    if rule == "roomy":  # else "straight"
        roomy = np.asarray(_checker(**observed, margin=ROOMY_M).valid_batch(clear), dtype=bool)
        return clear[int(np.argmax(roomy))] if roomy.any() else clear[0]
    checker = _checker(**observed)
    return next((goal for goal in clear if blocked_share(checker, start, goal[None])[0] == 0.0), clear[0])


def planning_rows(scenes: int, seed: int) -> list[dict]:
    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
    from lerobot_avoid_everything.expert import ExpertConfig, solve
    from lerobot_avoid_everything.scenes import FAMILIES, sample_scene_and_problems

    cfg = ExpertConfig()
    rows = []
    for family in FAMILIES:
        for i in range(scenes):
            scene, problems = sample_scene_and_problems(family, np.random.default_rng([seed, i]), 4, cfg.margin)
            cub, cyl = scene.arrays()
            checker = PlannerCollisionChecker(cub, cyl, margin=cfg.margin)
            for k, p in enumerate(problems):
                row = {"family": family, "type": p.problem_type}
                for rule in RULES:
                    try:
                        goal = rule_goal(rule, p.target_pose, p.start, {"cuboids": cub, "cylinders": cyl})
                    except NoAdmissibleGoalError:
                        row[rule] = False
                        continue
                    cfg.seed = 1000 * i + k
                    r = solve(checker, p.start, goal[None], cfg, np.random.default_rng([seed, i, k]))
                    row[rule] = bool(r.success)
                    row[f"{rule}_goal"] = goal
                    if rule == "straight":
                        row["straight_clear"] = blocked_share(checker, p.start, goal[None])[0] == 0.0
                rows.append(row)
    return rows


def policy_rows(rule: str, family: str, n: int, seed: int, out: Path) -> dict[str, list[dict]]:
    """The shipped checkpoint on `n` fresh problems of `family`, fully observed, the env handing it the goal of
    `rule`: each method's episodes, the network alone (`policy`) and through the run-time guard."""
    import lerobot_avoid_everything.sim.env as env_module
    from lerobot_avoid_everything.checkpoints import cpu_checkpoint
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate

    original = env_module.choose_goal

    def choose(target, start, checker, rule=rule):  # the env's checker is of what it observes: the primitives
        env = current[0]
        return rule_goal(rule, target, start, {"cuboids": env.problem.cuboids, "cylinders": env.problem.cylinders})

    current = [None]
    reset = env_module.AvoidEverythingEnv._choose_goal

    def choose_goal_method(self):
        current[0] = self
        return reset(self)

    env_module.choose_goal = choose
    env_module.AvoidEverythingEnv._choose_goal = choose_goal_method
    try:
        s = EvalSettings(
            methods=METHODS,
            policy_path=str(cpu_checkpoint()),
            family=family,
            num_problems=n,
            seed=seed,
            render_episodes=0,
            output_dir=str(out / f"{rule}_{family}"),
        )
        methods = evaluate(s, progress=lambda m: None)["methods"]
        return {m: methods[m]["episodes"] for m in METHODS}
    finally:
        env_module.choose_goal = original
        env_module.AvoidEverythingEnv._choose_goal = reset


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from bench_shipped import wilson

    from lerobot_avoid_everything.scenes import FAMILIES
    from lerobot_avoid_everything.scenes.base import PROBLEM_TYPES

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=50, help="scenes per family (4 problems each)")
    ap.add_argument("--seed", type=int, default=7, help="bench_goal's problems")
    ap.add_argument("--policy-problems", type=int, default=100)
    ap.add_argument("--policy-seed", type=int, default=33000, help="the guard benchmark's test problems")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = planning_rows(args.scenes, args.seed)
    plan_s = time.perf_counter() - t0
    groups = defaultdict(list)
    for r in rows:
        groups[(r["family"], r["type"])].append(r)
        groups[(r["family"], "all")].append(r)

    def rate(k: int, n: int) -> str:
        lo, hi = wilson(k, n)
        return f"{100 * k / n:.1f} [{lo:.0f}, {hi:.0f}]" if n else "–"

    head = "| family | type | problems | " + " | ".join(f"expert solves, `{r}` % [95 %]" for r in RULES)
    others = [r for r in RULES if r != "nearest"]
    head += "".join(f" | `{r}` differs from `nearest`" for r in others) + " | a clear straight path exists |"
    table = [head, "|---" * (4 + 2 * len(RULES)) + "|"]
    for family in FAMILIES:
        for t in (*PROBLEM_TYPES, "all"):
            g = groups.get((family, t), [])
            if not g:
                continue

            def differs(rule, g=g):
                both = [r for r in g if f"{rule}_goal" in r and "nearest_goal" in r]
                k = sum(bool(np.abs(r[f"{rule}_goal"] - r["nearest_goal"]).max() > 1e-9) for r in both)
                return f"{100 * k / max(len(both), 1):.0f} %"

            cells = [rate(sum(r[rule] for r in g), len(g)) for rule in RULES]
            table.append(
                f"| {family} | {t} | {len(g)} | "
                + " | ".join(cells)
                + "".join(f" | {differs(r)}" for r in others)
                + f" | {100 * sum(r.get('straight_clear', False) for r in g) / len(g):.0f} % |"
            )
    out = Path("outputs/bench_goal_rules")
    ptable = [
        "| rule | family | method | n | "
        + " | ".join(f"{t} success %" for t in PROBLEM_TYPES)
        + " | all success % | collision % |",
        "|---" * (6 + len(PROBLEM_TYPES)) + "|",
    ]
    for family in ("cubby", "tabletop"):
        for rule in RULES:
            for method, eps in policy_rows(rule, family, args.policy_problems, args.policy_seed, out).items():
                by = [[e for e in eps if e["problem_type"] == t] for t in PROBLEM_TYPES]
                cells = [rate(sum(e["success"] for e in b), len(b)) for b in by]
                cells += [
                    rate(sum(e["success"] for e in eps), len(eps)),
                    rate(sum(e["sphere_collision"] for e in eps), len(eps)),
                ]
                ptable.append(f"| `{rule}` | {family} | {method} | {len(eps)} | " + " | ".join(cells) + " |")
    md = f"""## Goal rules for tight spaces: the expert's single-goal solve rate and the policy's success

Machine: {machine()}. Command: `python benchmarks/bench_goal_rules.py --scenes {args.scenes} --policy-problems
{args.policy_problems}`. Each rule picks one goal per problem from what is observed (here the primitives), among the
target's IK solutions clear by {GOAL_MARGIN_M * 1000:g} mm (see the script's docstring): `nearest` (the former
`task.choose_goal`), `straight` (the nearest whose straight joint path from the start is clear, else `nearest`),
`least_blocked` (`task.choose_goal` now: the one whose straight path has the smallest share of states in
collision), `roomy` (the nearest
clear by {ROOMY_M * 100:g} cm, else `nearest`). "A clear straight path exists": the share of problems where
`straight` found one (at the expert's 5 mm margin), which a straight line to that goal would solve. Expert: the data expert (BIT*, 10,000 checks,
5 mm) on bench_goal's problems (seed {args.seed}, {args.scenes} scenes x 4 problems per family), {plan_s / 60:.1f}
min. Policy: the shipped checkpoint (trained on `nearest` goals), the network alone (`policy`) and through the run-time
guard (`policy_guarded`), fully observed, on the guard benchmark's test problems (seed {args.policy_seed}), the env
handing it the rule's goal. Brackets: 95 % Wilson intervals.

### The expert, given the rule's one goal

{chr(10).join(table)}

### The shipped policy, handed the rule's goal

{chr(10).join(ptable)}
"""
    write_section("goal_rules", md)
    print(md)


if __name__ == "__main__":
    main()
