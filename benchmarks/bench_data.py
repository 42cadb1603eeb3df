"""Expert-data generation and loading speed: `python benchmarks/bench_data.py [--problems N] [--reference-problems N]`.

Rewrites the `data` section of benchmarks/RESULTS.md with, per family: solve rate, solved problems per
core-second (planning + smoothing, one core), and path length of the default expert relative to a 20 s BIT*
run on the same problems (the baseline, same process, same smoothing); and the training-side loading rate of
a generated dataset through LeRobot's `LeRobotDataset` and a torch DataLoader.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import former_module, machine, write_section  # noqa: E402
from bench_foundation import FORMER_CHECKER  # noqa: E402

from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker  # noqa: E402
from lerobot_avoid_everything.expert import ExpertConfig, path_length, planner, solve  # noqa: E402
from lerobot_avoid_everything.scenes import FAMILIES, sample_scene_and_problems  # noqa: E402
from lerobot_avoid_everything.task import NoAdmissibleGoalError, choose_goal, observed_checker  # noqa: E402

# The shortcut loop before its geometry was compiled (the former expert's smoothing).
FORMER_SHORTCUT = "a6b2094"


@contextlib.contextmanager
def former_expert(former_trajectory):
    """`solve` shortcutting with the former loop while the block runs (the planner module's own name for it)."""
    current = planner.shortcut
    planner.shortcut = former_trajectory.shortcut
    try:
        yield
    finally:
        planner.shortcut = current


def family_row(
    family: str, former, former_trajectory, n_problems: int, n_reference: int, time_limit: float, seed: int = 0
) -> str:
    """One family's row: the expert on its checker with one call per edge, and the former expert (per-state
    callbacks, the checker of the `former` module, the shortcut loop of `former_trajectory`) on the same problems
    with the same seeds."""
    cfg = ExpertConfig(time_limit=time_limit)
    # 20 s of BIT*: the time limit alone decides (no check budget), or the reference would stop where the expert does.
    reference = ExpertConfig(planner="bitstar", time_limit=20.0, check_budget=None)
    solved = attempted = same = 0
    busy = former_busy = 0.0
    former_solved = 0
    failures: dict[str, int] = {}
    ratios = []
    scene_index = 0
    while attempted < n_problems:
        rng = np.random.default_rng([seed, scene_index])
        scene_index += 1
        scene, problems = sample_scene_and_problems(family, rng, 4)
        checker = PlannerCollisionChecker(*scene.arrays(), margin=cfg.margin)
        former_checker = former.PlannerCollisionChecker(*scene.arrays(), margin=cfg.margin)
        for k, p in enumerate(problems[: n_problems - attempted]):
            attempted += 1
            try:  # the goal the data is planned to: the task's rule, one per problem
                goal = choose_goal(p.target_pose, p.start, observed_checker(*scene.arrays()))[None]
            except NoAdmissibleGoalError:
                failures["no_admissible_goal"] = failures.get("no_admissible_goal", 0) + 1
                continue
            r = solve(checker, p.start, goal, cfg, np.random.default_rng([seed, scene_index, k]))
            with former_expert(former_trajectory):
                old = solve(former_checker, p.start, goal, cfg, np.random.default_rng([seed, scene_index, k]))
            busy += r.planning_time + r.smoothing_time
            former_busy += old.planning_time + old.smoothing_time
            former_solved += old.success
            same += r.reason == old.reason and (
                r.trajectory is None if old.trajectory is None else np.array_equal(r.trajectory, old.trajectory)
            )
            if not r.success:
                failures[r.reason] = failures.get(r.reason, 0) + 1
                continue
            solved += 1
            if len(ratios) < n_reference:
                ref = solve(checker, p.start, goal, reference, np.random.default_rng([seed, scene_index, k]))
                if ref.success:
                    ratios.append(path_length(r.trajectory) / path_length(ref.trajectory))
    ratio = f"{np.mean(ratios):.3f} (n = {len(ratios)})" if ratios else "–"
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(failures.items())) or "–"
    rate, former_rate = solved / busy, former_solved / former_busy
    return (
        f"| {family} | {solved}/{attempted} ({100 * solved / attempted:.0f} %) | {rate:.2f} | {former_rate:.2f} |"
        f" {rate / former_rate:.2f}x | {same}/{attempted} | {ratio} | {reasons} |"
    )


def _warm_up(former, former_trajectory) -> None:
    """One untimed tabletop problem with each checker: numba kernels compiled (or loaded from its cache) and the
    smoothing's first-use costs paid, so that no timed problem of the first family pays for them."""
    scene, problems = sample_scene_and_problems("tabletop", np.random.default_rng(0), 1)
    for checker_class, context in (
        (PlannerCollisionChecker, contextlib.nullcontext()),
        (former.PlannerCollisionChecker, former_expert(former_trajectory)),
    ):
        checker = checker_class(*scene.arrays(), margin=ExpertConfig().margin)
        with context:
            solve(checker, problems[0].start, problems[0].goals, ExpertConfig(), np.random.default_rng(0))


def loader_rows(tmp: Path) -> list[str]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.data.generation import GenerationConfig, build

    cfg = GenerationConfig(family="tabletop", num_scenes=4, problems_per_scene=4, expert={"time_limit": 0.3})
    build(cfg, tmp / "ds", "local/bench", progress=False)
    ds = LeRobotDataset("local/bench", root=tmp / "ds")
    rows = []
    for workers in (0, 2):
        loader = torch.utils.data.DataLoader(ds, batch_size=50, shuffle=True, num_workers=workers, drop_last=True)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < 3.0:
            for batch in loader:
                n += len(batch["action"])
        rows.append(
            f"| LeRobotDataset + DataLoader, batch 50, {workers} workers | {n / (time.perf_counter() - t0):,.0f} |"
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", type=int, default=24)
    ap.add_argument("--reference-problems", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=ExpertConfig().time_limit)
    args = ap.parse_args()
    torch.set_num_threads(1)
    former = former_module("lerobot_avoid_everything/collision/fast.py", FORMER_CHECKER, "former_fast")
    former_trajectory = former_module(
        "lerobot_avoid_everything/expert/trajectory.py", FORMER_SHORTCUT, "former_trajectory"
    )
    _warm_up(former, former_trajectory)
    rows = [
        family_row(f, former, former_trajectory, args.problems, args.reference_problems, args.time_limit)
        for f in FAMILIES
    ]
    with tempfile.TemporaryDirectory() as tmp:
        load = loader_rows(Path(tmp))
    d = ExpertConfig(time_limit=args.time_limit)
    md = f"""## Expert data: generation and loading

Machine: {machine()}. Command: `python benchmarks/bench_data.py --problems {args.problems} --reference-problems {args.reference_problems} --time-limit {args.time_limit}`.
Default expert: {d.planner}, {d.time_limit} s, margin {d.margin} m, {d.shortcut_iterations} shortcut iterations,
{d.fps} fps, at most {d.max_steps} steps, each problem planned to the one goal configuration of the task's rule
(`task.choose_goal`, as the data is; a problem without an admissible goal counts as attempted, not solved). Rates
are solved problems per second of planning + smoothing on one
core (scene and target sampling excluded). The former expert, on the same problems with the same seeds: OMPL's own
motion validator calling back into Python for every state, the checker of commit {FORMER_CHECKER} and the shortcut
loop of commit {FORMER_SHORTCUT} (both imported from the repository's history); now OMPL's validator order runs inside
the compiled checker, one call per edge, with the validity checks counted as before, so the check budget stops
planning at the same point, and a shortcut try's geometry is compiled (the same random draws, cheaper). Same trajectories: equal
outcome and bit-identical trajectory. Path length ratio: the default expert's joint-space length over a 20 s BIT*
run (same shortcutting and smoothing) on the same solved problems.

| family | solved | solved / core-second | former expert, solved / core-second | ratio | same trajectories as the former | path length vs 20 s BIT* | failures |
|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}

| training-side loading (contract features, no point clouds in the loader) | samples/s |
|---|---|
{chr(10).join(load)}
"""
    write_section("data", md)
    print(md)


if __name__ == "__main__":
    main()
