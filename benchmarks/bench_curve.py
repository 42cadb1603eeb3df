"""The learning curve of one `lerobot-train` run, from its saved checkpoints: teacher-forced figures on the
dataset's held-out `val` episodes and closed-loop success on fresh problems of each family, per checkpoint.

Run: `python benchmarks/bench_curve.py --run outputs/train/cpu --dataset data/ae_mix --families tabletop cubby`.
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


def main() -> None:
    from lerobot_avoid_everything.evaluation.runner import fresh_problems, load_policy

    ap = argparse.ArgumentParser()
    ap.add_argument("--run", required=True, help="a lerobot-train output_dir")
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--families", nargs="+", default=["tabletop", "cubby"])
    ap.add_argument("--problems", type=int, default=50)
    ap.add_argument("--every", type=int, default=1, help="use every n-th checkpoint (the last always)")
    args = ap.parse_args()
    info = json.loads((Path(args.dataset) / "meta" / "info.json").read_text())
    lo, hi = (int(x) for x in info["splits"]["val"].split(":"))
    frames, episodes = L.load_frames(args.dataset)
    held = {k: v[(episodes >= lo) & (episodes < hi)] for k, v in frames.items()}
    problems = {f: fresh_problems(f, args.problems, seed=4242) for f in args.families}
    ckpts = sorted(
        (p for p in (Path(args.run) / "checkpoints").iterdir() if p.name.isdigit()), key=lambda p: int(p.name)
    )
    ckpts = [c for i, c in enumerate(ckpts) if i % args.every == args.every - 1 or c == ckpts[-1]]
    train_cfg = json.loads((ckpts[-1] / "pretrained_model" / "train_config.json").read_text())
    batch = train_cfg["batch_size"]
    rows = []
    for ckpt in ckpts:
        policy, _, _ = load_policy(str(ckpt / "pretrained_model"))
        with torch.inference_mode():
            tf = L.teacher_forced(policy, held)
        row = {"step": int(ckpt.name), "samples": int(ckpt.name) * batch, **tf}
        for f, probs in problems.items():
            row[f] = L.closed_loop(policy, probs)
        rows.append(row)
        print(json.dumps(row), flush=True)
    (Path(args.run) / "curve.json").write_text(json.dumps(rows, indent=2))
    types = ("neutral-goal", "neutral-start", "task-oriented")
    head = (
        "| step | samples | held-out cosine | step ratio | "
        + " | ".join(
            f"{f}: success by type ({' / '.join(types)}) | {f}: all success / reached / collided" for f in args.families
        )
        + " |"
    )
    lines = [head, "|---" * (4 + 2 * len(args.families)) + "|"]
    for r in rows:
        cells = [
            " / ".join(f"{100 * r[f]['success_by_type'].get(t, float('nan')):.0f} %" for t in types)
            + f" | {100 * r[f]['success']:.0f} % / {100 * r[f]['reached']:.0f} % / {100 * r[f]['collided']:.0f} %"
            for f in args.families
        ]
        lines.append(
            f"| {r['step']:,} | {r['samples']:,} | {r['cosine']:.3f} | {r['step_ratio']:.2f} | "
            + " | ".join(cells)
            + " |"
        )
    write_section(
        "curve",
        f"""## Learning curve of the shipped CPU run

Machine: {machine()}. Command: `python benchmarks/bench_curve.py --run <run> --dataset <mixed tabletop + cubby
dataset> --problems {args.problems}`. The run: `configs/train_cpu.json` through `lerobot-train` on the dataset's
train split ({info["total_episodes"]:,} episodes in all); teacher-forced figures on its {hi - lo} `val`
episodes; closed loop on {args.problems} fresh problems per family (70 steps, the env's exact step, fully
observed).

{chr(10).join(lines)}
""",
    )


if __name__ == "__main__":
    main()
