"""ROPE and DAgger at CPU scale: collision rate and reach error before and after fine-tuning (cf. Figure 3).

`python benchmarks/bench_finetune.py` rewrites the `finetune` section of benchmarks/RESULTS.md and writes
`benchmarks/finetune_figure.png`. It generates a cubby dataset with the expert, pretrains the CPU preset on it
with `lerobot-train`, fine-tunes copies with `python -m lerobot_avoid_everything.finetune` (ROPE at
r = 0, 0.2, 0.5; conservative DAgger), and evaluates every checkpoint with the evaluation runner on the same
held-out cubby problems (fresh scenes, fully observed, 70-step protocol).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine, write_section  # noqa: E402
from bench_eval import dataset, train  # noqa: E402

from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate  # noqa: E402

HERE = Path(__file__).resolve().parent


def finetune(pretrained: Path, data: tuple[Path, str], out: Path, args: list[str]) -> tuple[Path, float]:
    root, repo_id = data
    cmd = [
        sys.executable,
        "-m",
        "lerobot_avoid_everything.finetune",
        f"--policy.path={pretrained}",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--output_dir={out}",
        "--policy.device=cpu",
        "--wandb.enable=false",
        "--policy.push_to_hub=false",
        *args,
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "MUJOCO_GL": "egl"}
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    return out / "checkpoints" / "last" / "pretrained_model", time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=30)
    ap.add_argument("--problems-per-scene", type=int, default=4)
    ap.add_argument("--pretrain-steps", type=int, default=1000)
    ap.add_argument("--finetune-steps", type=int, default=150)
    ap.add_argument("--eval-problems", type=int, default=24)
    ap.add_argument("--reuse", type=Path, help="a folder of a previous run (cubby/ and pretrain/) to start from")
    args = ap.parse_args()
    rows, points = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.reuse:  # the same dataset and pretrained checkpoint as an earlier run of this command
            data = (args.reuse / "cubby", "local/bench_eval_cubby")
            pretrained = args.reuse / "pretrain" / "checkpoints" / "last" / "pretrained_model"
        else:
            data = dataset(tmp / "cubby", args.scenes, args.problems_per_scene, seed=11)
            pretrained = train(data, tmp / "pretrain", args.pretrain_steps)
        common = [f"--steps={args.finetune_steps}", "--batch_size=32", f"--save_freq={args.finetune_steps}"]
        variants = {"pretrained (no fine-tuning)": (pretrained, 0.0)}
        for r in (0.0, 0.2, 0.5):
            variants[f"ROPE r = {r}"] = finetune(
                pretrained,
                data,
                tmp / f"rope_{r}",
                [*common, "--method=rope", f"--rope.ratio={r}", "--rope.rollout_batch_size=128"],
            )
        variants["conservative DAgger"] = finetune(
            pretrained,
            data,
            tmp / "dagger",
            [
                *common,
                "--method=dagger",
                "--dagger.expert=conservative",
                "--dagger.rollouts_per_round=64",
                f"--dagger.steps_per_round={args.finetune_steps}",
                "--dagger.workers=2",
            ],
        )
        for name, (ckpt, seconds) in variants.items():
            s = EvalSettings(
                methods=("policy",),
                policy_path=str(ckpt),
                family="cubby",
                num_problems=args.eval_problems,
                seed=5000,
                obs_type="scene",
                render_episodes=0,
                output_dir=str(tmp / "ev" / name),
            )
            summary = evaluate(s, progress=lambda m: None)["methods"]["policy"]["summary"]
            points.append((name, summary["sphere_collision_pct"], summary["position_error_cm"]))
            rows.append(
                f"| {name} | {summary['success_pct']:.1f} | {summary['reached_pct']:.1f} |"
                f" {summary['sphere_collision_pct']:.1f} | {summary['mesh_collision_pct']:.1f} |"
                f" {summary['position_error_cm']:.2f} | {seconds / 60:.1f} |"
            )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, coll, err in points:
        ax.scatter(err, coll, s=40)
        ax.annotate(name, (err, coll), textcoords="offset points", xytext=(5, 3), fontsize=8)
    ax.set(
        xlabel="final position error, cm",
        ylabel="collision rate %, sphere model",
        title="CPU-scale fine-tuning (cubby, held-out problems)",
    )
    fig.tight_layout()
    fig.savefig(HERE / "finetune_figure.png", dpi=100)
    md = f"""## Fine-tuning: ROPE and DAgger at CPU scale

Machine: {machine()}. Command: `python benchmarks/bench_finetune.py --scenes {args.scenes} --problems-per-scene {args.problems_per_scene} --pretrain-steps {args.pretrain_steps} --finetune-steps {args.finetune_steps} --eval-problems {args.eval_problems}`.
Pretraining: `lerobot-train --config_path=configs/train_cpu.json` for {args.pretrain_steps} steps on the expert's
cubby data{" (dataset and pretrained checkpoint reused from an earlier run: `--reuse`)" if args.reuse else ""}. Each fine-tune: `python -m lerobot_avoid_everything.finetune --policy.path=<pretrained>
--method=rope --rope.ratio=R --rope.rollout_batch_size=128 --steps={args.finetune_steps} --batch_size=32` (DAgger: `--method=dagger
--dagger.expert=conservative --dagger.rollouts_per_round=64`). Evaluation: the runner on {args.eval_problems}
fresh cubby problems (seed 5000), fully observed, 70 steps. Figure: `benchmarks/finetune_figure.png`.

| checkpoint | success % (AE) | reached % | collision % (spheres) | collision % (meshes) | position error cm | fine-tune minutes |
|---|---|---|---|---|---|---|
{chr(10).join(rows)}
"""
    write_section("finetune", md)
    print(md)
    print(json.dumps(points))


if __name__ == "__main__":
    main()
