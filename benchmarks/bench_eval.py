"""Evaluation throughput, and a first table of the CPU-preset policy against the classical baselines.

`python benchmarks/bench_eval.py` rewrites the `evaluation` section of benchmarks/RESULTS.md. It
1. times policy rollouts (problems per minute, fully observed, 70-step protocol) for the tiny and the
   full-size network, untrained (throughput does not depend on the weights: every episode runs 70 steps);
2. the CPU learning benchmark: generates a cubby dataset with the expert, trains the CPU preset
   (`configs/train_cpu.json`) on it with `lerobot-train` for a fixed number of steps, and evaluates it from the
   depth camera on fresh cubby problems next to the same network untrained, the expert on the true scene
   (oracle) and OctoMap + RRTConnect on the same depth frames.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine, write_section  # noqa: E402

from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate  # noqa: E402
from lerobot_avoid_everything.results_table import markdown_table  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = json.loads((ROOT / "configs" / "policy_tiny.json").read_text())  # the tests' smallest network


def _env() -> dict:
    return {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "MUJOCO_GL": "egl"}


def train(dataset: tuple[Path, str], out: Path, steps: int, overrides: dict | None = None, preset: bool = True) -> Path:
    root, repo_id = dataset
    exe = Path(sys.executable).with_name("lerobot-train")
    args = [
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--output_dir={out}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
    ]
    args = (
        [f"--config_path={ROOT / 'configs' / 'train_cpu.json'}"] if preset else ["--policy.type=avoid_everything"]
    ) + args
    args += [f"--policy.{k}={json.dumps(v).replace(' ', '')}" for k, v in (overrides or {}).items()]
    subprocess.run([str(exe), *args], env=_env(), check=True, capture_output=True, text=True)
    return out / "checkpoints" / "last" / "pretrained_model"


def dataset(root: Path, scenes: int, problems: int, seed: int) -> tuple[Path, str]:
    from lerobot_avoid_everything.data.generation import GenerationConfig, build

    cfg = GenerationConfig(family="cubby", num_scenes=scenes, problems_per_scene=problems, seed=seed)
    build(cfg, root, "local/bench_eval_cubby", progress=False)
    return root, "local/bench_eval_cubby"


def untrained_copy(ckpt: Path, out: Path, seed: int = 0) -> Path:
    """The checkpoint's folder (config, processors) with freshly initialised weights: the learning baseline."""
    import shutil

    import torch

    from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
    from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

    shutil.copytree(ckpt, out)
    torch.manual_seed(seed)
    AvoidEverythingPolicy(AvoidEverythingConfig.from_pretrained(ckpt)).save_pretrained(out)
    return out


def throughput(ckpt: Path, n: int, out: Path) -> float:
    s = EvalSettings(
        methods=("policy",),
        policy_path=str(ckpt),
        num_problems=n,
        seed=1000,
        batch_size=n,
        render_episodes=0,
        output_dir=str(out),
    )
    return evaluate(s, progress=lambda m: None)["methods"]["policy"]["problems_per_minute"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=40, help="training scenes (cubby)")
    ap.add_argument("--problems-per-scene", type=int, default=4)
    ap.add_argument("--steps", type=int, default=1500, help="lerobot-train steps of the CPU preset")
    ap.add_argument("--eval-problems", type=int, default=12)
    ap.add_argument("--throughput-problems", type=int, default=8)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = dataset(tmp / "cubby", args.scenes, args.problems_per_scene, seed=7)
        n_frames = json.loads((tmp / "cubby" / "meta" / "info.json").read_text())["total_frames"]
        tiny = train(data, tmp / "tiny", 1, TINY, preset=False)
        full = train(data, tmp / "full", 1, preset=False)
        rates = {
            "tiny": throughput(tiny, args.throughput_problems, tmp / "t1"),
            "full size": throughput(full, args.throughput_problems, tmp / "t2"),
        }
        t0 = time.perf_counter()
        cpu = train(data, tmp / "cpu", args.steps)
        train_min = (time.perf_counter() - t0) / 60
        s = EvalSettings(
            methods=("policy", "expert", "octomap_rrtconnect"),
            policy_path=str(cpu),
            family="cubby",
            num_problems=args.eval_problems,
            seed=2000,
            obs_type="depth",
            render_episodes=0,
            output_dir=str(tmp / "ev"),
        )
        results = evaluate(s, progress=lambda m: print(m, flush=True))
        untrained = evaluate(
            replace(
                s,
                methods=("policy",),
                policy_path=str(untrained_copy(cpu, tmp / "untrained")),
                output_dir=str(tmp / "ev_untrained"),
            ),
            progress=lambda m: None,
        )
    methods = results["methods"]
    results["methods"] = {
        "policy": methods.pop("policy"),
        "policy, untrained": untrained["methods"]["policy"],
        **methods,
    }
    table = markdown_table(results)
    ppm = {m: e["problems_per_minute"] for m, e in results["methods"].items()}
    md = f"""## Evaluation: throughput and a first comparison (cubby, depth camera)

Machine: {machine()}. Command: `python benchmarks/bench_eval.py --scenes {args.scenes} --problems-per-scene {args.problems_per_scene} --steps {args.steps} --eval-problems {args.eval_problems} --throughput-problems {args.throughput_problems}`.

Policy rollouts, fully observed, 70-step protocol, {args.throughput_problems} problems in one batch, MuJoCo
physics at 2 ms, both collision checks per step:

| network | problems / minute |
|---|---|
| tiny (tests' size) | {rates["tiny"]:.1f} |
| full size (paper) | {rates["full size"]:.1f} |

CPU preset trained with `lerobot-train --config_path=configs/train_cpu.json` for {args.steps} steps
(batch 32, {train_min:.1f} min) on {n_frames} expert frames from {args.scenes} cubby scenes, then evaluated on
{args.eval_problems} fresh cubby problems (other seeds) from the randomised depth camera (640×480), next to
the same network untrained (fresh weights, same processors: the learning baseline). The expert sees the true scene (oracle, {s.expert_time_limit} s budget); OctoMap + RRTConnect (5 mm, 5 s) sees the
same depth frames. Throughput of this run, problems / minute: {", ".join(f"{m} {v:.1f}" for m, v in ppm.items())}.

{table}
"""
    write_section("evaluation", md)
    print(md)


if __name__ == "__main__":
    main()
