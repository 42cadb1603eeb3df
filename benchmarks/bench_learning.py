"""Learning per sample: the Mπformer CPU preset against an MLP control, and what the network's scales cost.

Every variant trains in this process on the same frames of one generated tabletop dataset (split by episode),
with the policy's loss, noise, optimiser and schedule (`benchmarks/learning.py`), and is measured on held-out
frames (teacher-forced cosine and step-length ratio against the expert's step) and closed loop on fresh
tabletop problems (env step, 70 steps). Variants:
- `mlp`: the control, a 3-layer MLP on (normalised joints, target pose);
- `appendix, unit-scale init`: the appendix's tokens (no target token) with the initialisation of the first
  implementation: token-type embedding std 1, head std 1e-3 and no output scale;
- `appendix`: the same layers with the shipped initialisation (type std 0.02, head in units of `delta_scale`);
- `shipped`: `appendix` plus the target-pose token.

`--study goal` compares instead, on a dataset with goal configurations: the MLP control with the target pose
only and with the goal configuration, and the Mπformer without and with the goal token (the package's
default), each with closed-loop success per problem type, into the `learning_goal` section.

Run: `python benchmarks/bench_learning.py --root data/tt --steps 1500` (generate the data first with
`python -m dataset_builders.generate --family tabletop --num-scenes 300 --problems-per-scene 4 --workers 2
--root data/tt`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import learning as L  # noqa: E402
from benchmarks._results import machine, write_section  # noqa: E402

VARIANTS = {
    "mlp control": ("mlp", {"goal_token": False}),
    "appendix, unit-scale init": ("mpiformer", {"target_token": False, "goal_token": False, "delta_scale": 1.0}),
    "appendix": ("mpiformer", {"target_token": False, "goal_token": False}),
    "appendix + target token": ("mpiformer", {"goal_token": False}),
}
GOAL_VARIANTS = {
    "mlp control, target pose": ("mlp", {"goal_token": False}),
    "mlp control, target pose + goal": ("mlp_goal", {"goal_token": False}),
    "Mπformer, target token": ("mpiformer", {"goal_token": False}),
    "Mπformer, target + goal tokens (default)": ("mpiformer", {}),
}
PROBLEM_TYPES = ("neutral-goal", "neutral-start", "task-oriented")


def unit_scale_init(policy) -> None:
    """The first implementation's initialisation (nn.Embedding's std 1 token types, a 1e-3 head)."""
    torch.nn.init.normal_(policy.model.token_type.weight, std=1.0)
    torch.nn.init.normal_(policy.model.head.weight, std=1e-3)


def main() -> None:
    from lerobot_avoid_everything.evaluation.runner import fresh_problems

    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--eval-every", type=int, default=300)
    ap.add_argument("--problems", type=int, default=50)
    ap.add_argument("--study", choices=("scales", "goal"), default="scales")
    ap.add_argument("--variants", nargs="*", default=None)
    args = ap.parse_args()
    table = GOAL_VARIANTS if args.study == "goal" else VARIANTS
    frames, episodes = L.load_frames(args.root)
    train_frames, held = L.split_by_episode(frames, episodes)
    problems = fresh_problems("tabletop", args.problems, seed=777)
    curves = {}
    for name in args.variants or list(table):
        kind, extra = table[name]
        policy = L.make_policy(kind, L.cpu_preset(**extra))
        if name.startswith("appendix, unit"):
            unit_scale_init(policy)
        print(f"== {name}", flush=True)
        curves[name] = L.train(
            policy, train_frames, held, args.steps, 32, args.eval_every, on_eval=lambda p: L.closed_loop(p, problems)
        )
    Path("outputs").mkdir(exist_ok=True)
    Path(f"outputs/bench_learning_{args.study}.json").write_text(json.dumps(curves, indent=2))
    if args.study == "goal":
        return write_goal_section(args, curves, train_frames, held, problems)
    rows = [
        "| variant | samples | held-out cosine | step ratio | closed-loop success | reached | collided |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, curve in curves.items():
        for r in curve:
            rows.append(
                f"| {name} | {r['samples']:,} | {r['cosine']:.2f} | {r['step_ratio']:.2f} | "
                f"{100 * r['success']:.0f} % | {100 * r['reached']:.0f} % | {100 * r['collided']:.0f} % |"
            )
    n_train, n_held = len(train_frames["action"]), len(held["action"])
    write_section(
        "learning",
        f"""## Learning per sample: Mπformer CPU preset against an MLP control

Machine: {machine()}. Command: `python benchmarks/bench_learning.py --root <tabletop, 300 scenes> --steps {args.steps}`.
Same frames ({n_train:,} train, {n_held:,} held out by episode), loss, input noise, batch 32 and schedule for
every variant; closed loop on {args.problems} fresh tabletop problems (70 steps, the env's exact step).

{chr(10).join(rows)}
""",
    )


def write_goal_section(args, curves: dict, train_frames: dict, held: dict, problems: list) -> None:
    counts = {t: sum(p.problem_type == t for p in problems) for t in PROBLEM_TYPES}
    rows = [
        "| variant | samples | held-out cosine | "
        + " | ".join(f"{t} success (n={counts[t]})" for t in PROBLEM_TYPES)
        + " | all success | reached | collided |",
        "|---" * (len(PROBLEM_TYPES) + 7) + "|",
    ]
    for name, curve in curves.items():
        for r in curve:
            by_type = " | ".join(f"{100 * r['success_by_type'].get(t, float('nan')):.0f} %" for t in PROBLEM_TYPES)
            rows.append(
                f"| {name} | {r['samples']:,} | {r['cosine']:.2f} | {by_type} | {100 * r['success']:.0f} % | "
                f"{100 * r['reached']:.0f} % | {100 * r['collided']:.0f} % |"
            )
    write_section(
        "learning_goal",
        f"""## Learning with the goal configuration: MLP control and Mπformer, with and without it

Machine: {machine()}. Command: `python benchmarks/bench_learning.py --study goal --root <tabletop dataset with
goals> --steps {args.steps} --eval-every {args.eval_every} --problems {args.problems}`. Same frames
({len(train_frames["action"]):,} train, {len(held["action"]):,} held out by episode), loss, input noise, batch 32
and schedule (the CPU preset's) for every variant, in one process; closed loop on {args.problems} fresh tabletop
problems (70 steps, the env's exact step, the env's goal by `task.choose_goal`), success per problem type.
The MLP controls see no obstacles.

{chr(10).join(rows)}
""",
    )


if __name__ == "__main__":
    main()
