"""Expert timing: trajectories that start and end at rest against near-constant speed (appendix B's "paths
with similar velocities"), on the same planned problems.

Figures (per family): solve rate, steps per trajectory, the mean largest-joint first step (against the
policy's input noise σ = 0.015 rad per joint, whose largest-joint value over 7 joints is ≈ 0.03 rad) and the
share of all steps smaller than that noise. Run: `python -m benchmarks.bench_timing [--problems 24]`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._results import machine, write_section  # noqa: E402
from lerobot_avoid_everything.evaluation.baselines import expert_plan
from lerobot_avoid_everything.evaluation.runner import fresh_problems
from lerobot_avoid_everything.expert.planner import ExpertConfig
from lerobot_avoid_everything.expert.trajectory import TIMINGS

NOISE_MAX_JOINT = 0.015 * 2.0  # rad: E[max_j |N(0, 0.015²)|] over 7 joints ≈ 2 σ


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", type=int, default=24)
    args = ap.parse_args(argv)
    rows = [
        "| family | timing | solved | steps (mean) | first step (rad) | last step (rad) | steps < noise |",
        "|---|---|---|---|---|---|---|",
    ]
    for family in ("tabletop", "cubby"):
        problems = fresh_problems(family, args.problems, seed=123)
        for timing in TIMINGS:
            trajs = [expert_plan(p, ExpertConfig(timing=timing), seed=i).trajectory for i, p in enumerate(problems)]
            ok = [t for t in trajs if t is not None]
            steps = [np.abs(np.diff(t, axis=0)).max(axis=1) for t in ok]
            first = np.mean([s[0] for s in steps])
            small = np.mean(np.concatenate(steps) < NOISE_MAX_JOINT)
            last = np.mean([s[-1] for s in steps])
            rows.append(
                f"| {family} | `{timing}` | {len(ok)}/{len(trajs)} | {np.mean([len(t) for t in ok]):.1f} | "
                f"{first:.3f} | {last:.3f} | {100 * small:.0f} % |"
            )
    table = "\n".join(rows)
    print(table)
    write_section(
        "timing",
        f"""## Expert timing: at rest at the ends, or at near-constant speed

Machine: {machine()}. Command: `python benchmarks/bench_timing.py --problems {args.problems}`. The same fresh
problems planned by the default expert, timed each way (`ExpertConfig.timing`). "First/last step": the
largest joint change of the first/last step; "steps < noise": the share of all steps whose largest joint change is below the policy's input noise
(σ = 0.015 rad per joint, ≈ 0.03 rad for the largest of 7). A policy trained on rest-to-rest data sees a
start state whose expert step is inside its noise and creeps.

{table}
""",
    )


if __name__ == "__main__":
    main()
