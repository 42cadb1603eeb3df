"""The shipped CPU checkpoint on fresh problems, beside the classical baselines, and its packaging.

For each family: fully observed (policy, and the data expert on the true scene as an oracle) and from the
randomised depth camera (policy, and OctoMap + RRTConnect on the same frame), through the evaluation runner.
Results land under `<run>/eval/<family>_<obs>/` (the model card reads them), a summary in RESULTS.md
("shipped"). With `--ship`, the run's last checkpoint is copied into the package
(`lerobot_avoid_everything/checkpoints/cpu_tabletop_cubby`) with its model card.

Run: `python benchmarks/bench_shipped.py --run outputs/train/cpu_mix --problems 200 --baseline-problems 50
[--ship]` (a rerun keeps the evaluations already written).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._results import machine, write_section  # noqa: E402

SHIPPED_FILES = ("config.json", "model.safetensors", "train_config.json")


def ship(run: Path) -> Path:
    """Copy the run's last checkpoint (weights, config, processors) into the package and write its card."""
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    import lerobot_avoid_everything.policy  # noqa: F401  (registers the policy type)
    from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT
    from lerobot_avoid_everything.policy.card import render_model_card
    from lerobot_avoid_everything.policy.loading import load_policy

    src = run / "checkpoints" / "last" / "pretrained_model"
    if CPU_CHECKPOINT.exists():
        shutil.rmtree(CPU_CHECKPOINT)
    CPU_CHECKPOINT.mkdir(parents=True)
    for f in src.iterdir():
        if f.name in SHIPPED_FILES or f.name.startswith("policy_"):  # the pre/post-processor files
            shutil.copy2(f, CPU_CHECKPOINT / f.name)
    cfg = TrainPipelineConfig.from_pretrained(src)
    cfg.output_dir = run
    policy, _, _ = load_policy(str(CPU_CHECKPOINT))
    meta = LeRobotDatasetMetadata(cfg.dataset.repo_id, root=cfg.dataset.root)
    card = render_model_card(policy, cfg, meta, tags=["cpu"])
    (CPU_CHECKPOINT / "README.md").write_text(str(card))
    return CPU_CHECKPOINT


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k/n, in per cent."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5 / (1 + z * z / n)
    return 100 * (centre - half), 100 * (centre + half)


def intervals(results: dict) -> str:
    """One line per method: success and collision rates with their 95 % intervals."""
    lines = []
    for method, entry in results["methods"].items():
        eps = entry["episodes"]
        n = len(eps)
        parts = []
        for key, name in (("success", "success"), ("sphere_collision", "collision (spheres)")):
            k = sum(bool(e[key]) for e in eps)
            lo, hi = wilson(k, n)
            parts.append(f"{name} {k}/{n} = {100 * k / n:.1f} % [{lo:.1f}, {hi:.1f}]")
        lines.append(f"- {method}: " + "; ".join(parts))
    return "\n".join(lines)


def main() -> None:
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate
    from lerobot_avoid_everything.results_table import markdown_table, type_table

    ap = argparse.ArgumentParser()
    ap.add_argument("--run", type=Path, required=True, help="the lerobot-train output_dir of the CPU recipe")
    ap.add_argument("--problems", type=int, default=200)
    ap.add_argument("--baseline-problems", type=int, default=50)
    ap.add_argument("--families", nargs="+", default=["tabletop", "cubby"])
    ap.add_argument("--ship", action="store_true", help="copy the checkpoint and its card into the package")
    args = ap.parse_args()
    ckpt = args.run / "checkpoints" / "last" / "pretrained_model"
    sections = []
    for family in args.families:
        for obs_type, baseline in (("scene", "expert"), ("depth", "octomap_rrtconnect")):
            # The baselines plan per problem (OctoMap + RRTConnect ~8 s each on 2 cores): they get the first
            # `--baseline-problems` of the same problem set, in their own folder.
            runs = (
                ("policy", args.problems, f"{family}_{obs_type}"),
                (baseline, min(args.baseline_problems, args.problems), f"{family}_{obs_type}_{baseline}"),
            )
            for method, n, name in runs:
                out = args.run / "eval" / name
                t0 = time.perf_counter()
                if (out / "results.json").exists():  # finished earlier: keep it (a rerun resumes)
                    results = json.loads((out / "results.json").read_text())
                else:
                    settings = EvalSettings(
                        methods=(method,),
                        policy_path=str(ckpt),
                        family=family,
                        num_problems=n,
                        seed=90_000,
                        obs_type=obs_type,
                        batch_size=25,
                        render_episodes=2,
                        output_dir=str(out),
                    )
                    results = evaluate(settings, progress=lambda m: print(m, flush=True))
                minutes = (time.perf_counter() - t0) / 60
                if minutes < 0.05:  # kept from an earlier run: its own rate says how long it took
                    minutes = n / results["methods"][method]["problems_per_minute"]
                sections.append(
                    f"### {family}, {obs_type} observation: {method} on {n} fresh problems "
                    f"({minutes:.1f} min)\n\n{type_table(results)}\n\n{markdown_table(results)}\n\n{intervals(results)}"
                )
                print(sections[-1], flush=True)
    write_section(
        "shipped",
        f"""## The shipped CPU checkpoint on fresh problems

Machine: {machine()}. Command: `python benchmarks/bench_shipped.py --run <run of the README's recipe> --problems
{args.problems} --baseline-problems {args.baseline_problems}`. Problems sampled fresh (seed 90000, never in the
training data); the baselines get the first {args.baseline_problems} of them. 70 policy steps, the env's exact step; `success` is reached (1 cm, 15°) with no sphere-model collision up to that step. The expert is an
oracle (the true scene, ten times the data expert's planning budget); OctoMap + RRTConnect plans on the same
depth frame the policy sees. Brackets: 95 % Wilson intervals.

{chr(10).join(sections)}
""",
    )
    if args.ship:
        print(f"shipped to {ship(args.run)}")


if __name__ == "__main__":
    main()
