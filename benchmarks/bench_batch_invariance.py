"""Batch-invariant obstacle samples in the policy's deterministic mode: what they change for a user.

    python benchmarks/bench_batch_invariance.py      # writes the "batch_invariance" section of RESULTS.md

In deterministic mode (evaluation, the reach loop) the policy samples each scene's obstacle cloud from a fixed
seed. Before, the draws of a batch were shared out row by row, so a problem's cloud, hence its action, depended
on the other problems in its batch and on the batch size; now every row uses the same uniform draws
(`sample_scene_surface(..., batch_invariant=True)`), which is also what makes N training processes of batch B/N
equal one of batch B. Measured on the shipped CPU checkpoint, in the same process:
- the largest action difference for the same problems evaluated at batch 1 and at batch 8, each way;
- success and collisions per family and problem type on fresh problems (the shipped figures' seed), each way.
"""

from __future__ import annotations

import contextlib
import sys
import tempfile
from pathlib import Path
from unittest import mock

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine, write_section  # noqa: E402

import lerobot_avoid_everything.policy.modeling_avoid_everything as modeling  # noqa: E402
from lerobot_avoid_everything.checkpoints import cpu_checkpoint  # noqa: E402
from lerobot_avoid_everything.geometry.sampling import sample_scene_surface  # noqa: E402

PROBLEMS, SEED = 100, 90000


def _former(cub, cyl, n, generator=None, batch_invariant=False):
    return sample_scene_surface(cub, cyl, n, generator)  # rows drawn one after another, as before


def _ways():
    return {
        "batch-invariant (now)": None,
        "row after row (before)": mock.patch.object(modeling, "sample_scene_surface", _former),
    }


def action_spread() -> list[str]:
    from lerobot_avoid_everything.policy.loading import load_policy
    from lerobot_avoid_everything.scenes import sample_scene_and_problems

    policy, pre, post = load_policy(str(cpu_checkpoint()))
    rng = np.random.default_rng(7)
    rows = []
    while len(rows) < 8:
        scene, problems = sample_scene_and_problems("cubby", rng, 4)
        cub, cyl = scene.arrays(40, 16)
        rows += [(p, cub, cyl) for p in problems]
    batch = {
        "observation.state": torch.tensor(np.stack([p.start for p, _, _ in rows[:8]]), dtype=torch.float32),
        "observation.goal": torch.tensor(np.stack([p.start for p, _, _ in rows[:8]]), dtype=torch.float32),
        "observation.target": torch.tensor(np.stack([p.target_pose for p, _, _ in rows[:8]]), dtype=torch.float32),
        "observation.scene.cuboids": torch.tensor(np.stack([c for _, c, _ in rows[:8]]), dtype=torch.float32),
        "observation.scene.cylinders": torch.tensor(np.stack([c for _, _, c in rows[:8]]), dtype=torch.float32),
    }
    out = []
    for name, patch in _ways().items():
        with patch or contextlib.nullcontext():
            together = post(policy.select_action(pre(dict(batch))))
            alone = torch.cat(
                [post(policy.select_action(pre({k: v[i : i + 1] for k, v in batch.items()}))) for i in range(8)]
            )
        out.append(f"| {name} | {float((together - alone).abs().max()):.2e} |")
    return ["| obstacle samples | max abs action difference, batch 8 against batch 1, rad |", "|---|---|", *out]


def success_table() -> list[str]:
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate
    from lerobot_avoid_everything.results_table import type_table

    lines = []
    with tempfile.TemporaryDirectory() as d:
        for name, patch in _ways().items():
            for family in ("tabletop", "cubby"):
                settings = EvalSettings(
                    methods=("policy",),
                    policy_path=str(cpu_checkpoint()),
                    family=family,
                    num_problems=PROBLEMS,
                    seed=SEED,
                    batch_size=10,
                    render_episodes=0,
                    output_dir=f"{d}/{family}_{len(lines)}",
                )
                with patch or contextlib.nullcontext():
                    results = evaluate(settings)
                table = type_table(results).splitlines()
                if not lines:
                    lines += [table[0].replace("| method |", "| obstacle samples |"), table[1]]
                lines += [row.replace("| policy |", f"| {name} |", 1) for row in table[2:]]
    return lines


def main() -> None:
    md = [
        "## Batch-invariant obstacle samples (`benchmarks/bench_batch_invariance.py`)",
        "",
        f"Machine: {machine()}. The shipped CPU checkpoint, deterministic mode, the same process; {PROBLEMS} fresh"
        f" problems per family (seed {SEED}, the first {PROBLEMS} of the shipped figures' set), fully observed,"
        " batches of 10.",
        "",
        *action_spread(),
        "",
        *success_table(),
        "",
        "The two samplings draw different points from the same surfaces (as many, with the same area"
        " weighting); the rows above are what that changes on these problems, and the first table shows that a"
        " problem's action no longer depends on its batch.",
    ]
    write_section("batch_invariance", "\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
