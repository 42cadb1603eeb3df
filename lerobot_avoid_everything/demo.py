"""The README's main job on its embedded default: `python -m lerobot_avoid_everything.demo`.

The chain: check the robot model (spheres, IK, the collision model against MuJoCo, the planner checker),
generate a small cubby dataset with the expert (LeRobotDataset v3), train the CPU preset on it with
`lerobot-train` (a short run: it shows the pipeline, it does not reach yet), and evaluate in MuJoCo the
checkpoint shipped inside the package (trained on 2 cores by the README's recipe) on fresh tabletop and cubby
problems, the network alone and through the run-time guard (`collision.guard`), beside the short run's on cubby:
fully observed next to the expert on the true scene, and from the randomised depth camera next to OctoMap +
RRTConnect. Tables are printed, success per problem type first; the
report (JSON), plots and rendered rollouts land under `--output-dir`. Runs headless (the package picks MuJoCo's EGL backend when there is no display).
"""

from __future__ import annotations

import json
import time
from datetime import datetime
from pathlib import Path

import numpy as np


def _stage(name: str) -> None:
    print(f"\n== {name}", flush=True)


def run(output_dir: Path, seed: int = 0, train_steps: int = 300, eval_problems: int = 9) -> dict:
    import torch

    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
    from lerobot_avoid_everything.collision.mujoco_validation import random_clutter, validate
    from lerobot_avoid_everything.robot import constants as C
    from lerobot_avoid_everything.robot.ik import inverse_kinematics
    from lerobot_avoid_everything.robot.kinematics import frame_pose
    from lerobot_avoid_everything.robot.spheres import sphere_model

    rng = np.random.default_rng(seed)
    report: dict = {"seed": seed}

    _stage("robot model")
    keys = ("spheres", "inside_fraction", "worst_miss_mm", "worst_protrusion_mm")
    report["spheres"] = {name: {k: r[k] for k in keys} for name, r in sphere_model().report.items()}
    for name, r in report["spheres"].items():
        print(
            f"{name} set: {r['spheres']} spheres cover {100 * r['inside_fraction']:.2f} % of the link surfaces"
            f" (worst miss {r['worst_miss_mm']:.1f} mm, worst protrusion {r['worst_protrusion_mm']:.1f} mm)"
        )

    _stage("inverse kinematics round trip")
    qs = rng.uniform(C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER, (50, 7))
    targets = frame_pose(torch.as_tensor(qs)).numpy()
    solutions = inverse_kinematics(targets)
    errors = [
        float(np.abs(frame_pose(torch.as_tensor(s)).numpy() - t).max())
        for s, t in zip(solutions, targets, strict=True)
        if len(s)
    ]
    report["ik"] = {"poses": len(qs), "solved": len(errors), "max_fk_error": max(errors)}
    print(f"IK solved {len(errors)}/{len(qs)} poses, FK round-trip error <= {max(errors):.1e}")

    _stage("sphere model against MuJoCo mesh contacts")
    v = validate(num_scenes=10, configs_per_scene=200, seed=seed)
    report["mujoco_agreement"] = v
    print(
        f"{v['configurations']} configurations: agreement {100 * v['agreement']:.1f} %,"
        f" false negatives {100 * v['false_negative_rate']:.2f} % (deepest {v['false_negative_depth_mm_max']:.1f} mm)"
    )

    _stage("planner collision checker")
    while True:  # a scene the robot fits in (random clutter can swallow the base column)
        cub, cyl = random_clutter(rng, 8, 4)
        checker = PlannerCollisionChecker(cub, cyl, margin=0.005)
        if checker.is_valid(C.NEUTRAL_CONFIG):
            break
    checker.valid_batch(qs[:2])  # compile (cached on disk after the first run)
    batch = rng.uniform(C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER, (200_000, 7))
    t0 = time.perf_counter()
    valid = checker.valid_batch(batch)
    rate = len(batch) / (time.perf_counter() - t0)
    report["planner_checker"] = {"configs_per_s": rate, "valid_fraction": float(valid.mean()), "primitives": 12}
    print(f"{rate:,.0f} configurations/s on one core against 12 random primitives; {100 * valid.mean():.1f} % valid")

    _stage("expert dataset (cubby, LeRobotDataset v3)")
    from lerobot_avoid_everything.data.generation import GenerationConfig, build

    gen = GenerationConfig(family="cubby", num_scenes=6, problems_per_scene=3, seed=seed)
    summary = build(gen, output_dir / "dataset", "local/avoid_everything_demo_cubby", workers=2)
    s = summary["statistics"]
    report["dataset"] = {"root": str(output_dir / "dataset"), **s, "splits": summary["splits"]}
    print(
        f"{s['solved']}/{s['problems']} problems solved, {s['mean_time_per_problem_s']:.2f} s per problem,"
        f" mean length {s['mean_length']:.0f} steps; dataset at {output_dir / 'dataset'}"
    )

    _stage("lerobot-train --policy.type=avoid_everything (CPU preset, short run)")
    report["training"] = train(output_dir, steps=train_steps)
    t = report["training"]
    print(f"BC loss {t['first_bc']:.3f} -> {t['last_bc']:.3f} in {t['steps']} steps; checkpoint {t['checkpoint']}")

    from lerobot_avoid_everything.checkpoints import cpu_checkpoint
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate
    from lerobot_avoid_everything.results_table import markdown_table, summary_lines, type_table

    report["evaluation"] = {}
    # The shipped checkpoint on both families it was trained on; the short run (it does not reach yet) on the
    # demo dataset's family only.
    runs = (
        ("shipped CPU checkpoint", str(cpu_checkpoint()), ("tabletop", "cubby"), "shipped"),
        (f"{train_steps}-step run", t["checkpoint"], ("cubby",), "short_run"),
    )
    for obs_type, baseline, title, beside in (
        ("scene", "expert", "fully observed", ", beside the expert on the true scene (oracle)"),
        ("depth", "octomap_rrtconnect", "from the depth camera", ", beside OctoMap + RRTConnect"),
    ):
        report["evaluation"][obs_type] = {}
        for name, path, families, tag in runs:
            for family in families:
                baseline_note = beside if tag == "shipped" else ""
                _stage(f"MuJoCo evaluation of the {name} on {family} problems, {title}{baseline_note}")
                out = output_dir / f"eval_{obs_type}_{tag}_{family}"
                # The network alone and through the run-time guard, on the same problems.
                settings = EvalSettings(
                    methods=("policy", "policy_guarded", baseline) if tag == "shipped" else ("policy",),
                    policy_path=path,
                    family=family,
                    num_problems=eval_problems,
                    seed=seed + 1000,
                    obs_type=obs_type,
                    render_episodes=1,
                    output_dir=str(out),
                )
                results = evaluate(settings, progress=lambda m: print(m, flush=True))
                for m, e in results["methods"].items():
                    who = {"policy": name, "policy_guarded": f"{name} + guard"}.get(m, m)
                    report["evaluation"][obs_type].setdefault(family, {})[who] = {
                        "summary": e["summary"],
                        "by_group": {g: v["success_pct"] for g, v in e["by_group"].items()},
                    }
                print(type_table(results))
                print()
                print(markdown_table(results))
                print("\n".join(summary_lines(results)))
                print(f"plots and rollouts: {out.resolve()}")

    output_dir.mkdir(parents=True, exist_ok=True)
    path = output_dir / "report.json"
    path.write_text(json.dumps(report, indent=2))
    print(f"\nreport written to {path}; outputs under {output_dir.resolve()}")
    return report


def train(output_dir: Path, steps: int) -> dict:
    """Train the CPU preset on the demo dataset with LeRobot's own `lerobot-train`, streaming its log."""
    import os
    import re
    import subprocess
    import sys

    preset = Path(__file__).resolve().parents[1] / "configs" / "train_cpu.json"
    exe = Path(sys.executable).with_name("lerobot-train")
    run_dir = output_dir / "train"
    cmd = [
        str(exe),
        f"--config_path={preset}",
        "--dataset.repo_id=local/avoid_everything_demo_cubby",
        f"--dataset.root={output_dir / 'dataset'}",
        f"--output_dir={run_dir}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        f"--log_freq={max(1, min(10, steps))}",
    ]
    print(" ".join(cmd), flush=True)
    bcs = []
    # The dataset is local: nothing is fetched from the Hub, so a machine without its network trains too.
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env) as proc:
        for line in proc.stdout:
            if m := re.search(r"step:(\S+) .* bc:([0-9.]+)", line):
                bcs.append(float(m.group(2)))
                print(f"  step {m.group(1)}: bc {m.group(2)}", flush=True)
    if proc.returncode != 0:
        raise RuntimeError(f"lerobot-train failed with exit code {proc.returncode}")
    return {
        "steps": steps,
        "first_bc": bcs[0],
        "last_bc": bcs[-1],
        "checkpoint": str(run_dir / "checkpoints" / "last" / "pretrained_model"),
    }


def main(argv: list[str] | None = None) -> None:
    from lerobot_avoid_everything._cli import ArgumentParser, check_at_least, error_text

    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--output-dir", type=Path, default=Path("outputs") / "demo" / datetime.now().strftime("%Y%m%d-%H%M%S")
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--train-steps", type=int, default=300)
    parser.add_argument("--eval-problems", type=int, default=9, help="fresh problems per family")
    args = parser.parse_args(argv)
    try:
        check_at_least({"--train-steps": args.train_steps, "--eval-problems": args.eval_problems}, 1)
        check_at_least({"--seed": args.seed}, 0)
    except ValueError as exc:
        parser.error(error_text(exc).replace("`", ""))
    run(args.output_dir, args.seed, args.train_steps, args.eval_problems)


if __name__ == "__main__":
    main()
