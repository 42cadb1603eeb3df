"""Learning per sample: the Mπformer CPU preset against an MLP control, and what the network's scales cost.

Every variant trains in this process on the same frames of one generated tabletop dataset (split by episode),
with the policy's loss, noise, optimiser and schedule (`benchmarks/learning.py`), and is measured on held-out
frames (teacher-forced cosine and step-length ratio against the expert's step) and closed loop on fresh
tabletop problems (env step, 70 steps). Variants:
- `mlp`: the control, a 3-layer MLP on (normalised joints, target pose);
- `appendix, unit-scale init`: the appendix's tokens (no target token) with the initialisation of the first
  implementation: token-type embedding std 1, head std 1e-3 and no output scale;
- `appendix`: the same layers with the shipped initialisation (type std 0.02, head in units of `delta_scale`);
- `shipped`: `appendix` plus the target-pose token (the package's default).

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
    "mlp control": ("mlp", {}),
    "appendix, unit-scale init": ("mpiformer", {"target_token": False, "delta_scale": 1.0}),
    "appendix": ("mpiformer", {"target_token": False}),
    "shipped (appendix + target token)": ("mpiformer", {}),
}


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
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS))
    args = ap.parse_args()
    frames, episodes = L.load_frames(args.root)
    train_frames, held = L.split_by_episode(frames, episodes)
    problems = fresh_problems("tabletop", args.problems, seed=777)
    curves = {}
    for name in args.variants:
        kind, extra = VARIANTS[name]
        policy = L.make_policy(kind, L.cpu_preset(**extra))
        if name.startswith("appendix, unit"):
            unit_scale_init(policy)
        print(f"== {name}", flush=True)
        curves[name] = L.train(
            policy, train_frames, held, args.steps, 32, args.eval_every, on_eval=lambda p: L.closed_loop(p, problems)
        )
    Path("outputs").mkdir(exist_ok=True)
    Path("outputs/bench_learning.json").write_text(json.dumps(curves, indent=2))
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


if __name__ == "__main__":
    main()
