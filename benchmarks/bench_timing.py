"""Expert timing: trajectories that start and end at rest against near-constant speed (appendix B's "paths
with similar velocities"), on the same planned problems.

Figures (per family): solve rate, steps per trajectory, the mean largest-joint first step (against the
policy's input noise σ = 0.015 rad per joint, whose largest-joint value over 7 joints is ≈ 0.03 rad) and the
share of all steps smaller than that noise. Run: `python -m benchmarks.bench_timing [--problems 24]`.
"""

from __future__ import annotations

import argparse

import numpy as np

from lerobot_avoid_everything.evaluation.baselines import expert_plan
from lerobot_avoid_everything.evaluation.runner import fresh_problems
from lerobot_avoid_everything.expert.planner import ExpertConfig

NOISE_MAX_JOINT = 0.015 * 2.0  # rad: E[max_j |N(0, 0.015²)|] over 7 joints ≈ 2 σ


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", type=int, default=24)
    args = ap.parse_args(argv)
    print("| family | timing | solved | steps (mean) | first step, max joint (rad) | steps < noise |")
    print("|---|---|---|---|---|---|")
    for family in ("tabletop", "cubby"):
        problems = fresh_problems(family, args.problems, seed=123)
        for rest in (True, False):
            trajs = [expert_plan(p, ExpertConfig(rest_at_ends=rest), seed=i).trajectory for i, p in enumerate(problems)]
            ok = [t for t in trajs if t is not None]
            steps = [np.abs(np.diff(t, axis=0)).max(axis=1) for t in ok]
            first = np.mean([s[0] for s in steps])
            small = np.mean(np.concatenate(steps) < NOISE_MAX_JOINT)
            name = "rest at ends" if rest else "constant speed"
            print(f"| {family} | {name} | {len(ok)}/{len(trajs)} | {np.mean([len(t) for t in ok]):.1f} | "
                  f"{first:.3f} | {100 * small:.0f} % |")  # fmt: skip


if __name__ == "__main__":
    main()
