"""What a GPU user needs to know, measured in one command of under 10 minutes: `bash benchmarks/gpu_check.sh`.

1. the device (name, memory, torch and CUDA versions);
2. the CUDA tests (`pytest -m cuda`: point ops, kinematics and the tiny policy on CUDA against the CPU);
3. the full-size step (the paper's network, batch 1) in fp32 and bf16, with the action difference;
4. training samples/s and peak memory of the paper preset (batch 50, AdamW, forward + backward + step);
5. a generated tabletop + cubby dataset (200 scenes on every CPU core);
6. `lerobot-train` of the paper preset on it for a few minutes: steps/s and the loss it reaches.

It writes the "gpu" section of benchmarks/RESULTS.md and `gpu_check.json` in its work folder (`$OUT` when set). Without a
CUDA device it says so in one line and exits 0. `--device cpu --quick` runs the same path on toy sizes (a check
of the script itself, on any machine).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import ROOT, machine, write_section  # noqa: E402

TINY = json.loads((ROOT / "configs" / "policy_tiny.json").read_text())


def _config(device: str, quick: bool, **extra):
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig

    shapes = {
        "observation.state": (7,),
        "observation.target": (7,),
        "observation.goal": (7,),
        "observation.scene.cuboids": (40, 10),
        "observation.scene.cylinders": (16, 9),
    }
    sizes = dict(TINY) if quick else {}
    sa = sizes.pop("sa_widths", None)
    cfg = AvoidEverythingConfig(
        input_features={k: PolicyFeature(FeatureType.STATE, s) for k, s in shapes.items()},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))},
        device=device,
        **sizes,
        **extra,
    )
    if sa is not None:
        cfg.sa_widths = tuple(tuple(w) for w in sa)
    return cfg


def _batches(n: int, batch: int, device: str, seed: int = 0) -> list[dict]:
    from lerobot_avoid_everything.robot.constants import clamp_to_limits
    from lerobot_avoid_everything.scenes import sample_scene_and_problems

    rng = np.random.default_rng(seed)
    rows = []
    while len(rows) < n * batch:
        scene, problems = sample_scene_and_problems("cubby", rng, 4)
        cub, cyl = scene.arrays(40, 16)
        for p in problems:
            q = np.asarray(p.start, dtype=np.float32)
            rows.append((q, p.target_pose.astype(np.float32), cub, cyl))
    out = []
    for i in range(n):
        chunk = rows[i * batch : (i + 1) * batch]
        q = torch.as_tensor(np.stack([r[0] for r in chunk]))
        out.append(
            {
                "observation.state": q.to(device),
                "observation.goal": clamp_to_limits(q + 0.3).to(device),
                "observation.target": torch.as_tensor(np.stack([r[1] for r in chunk])).to(device),
                "observation.scene.cuboids": torch.as_tensor(np.stack([r[2] for r in chunk]), dtype=torch.float32).to(
                    device
                ),
                "observation.scene.cylinders": torch.as_tensor(np.stack([r[3] for r in chunk]), dtype=torch.float32).to(
                    device
                ),
                "action": clamp_to_limits(q + 0.02).to(device),
            }
        )
    return out


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def step_latency(device: str, quick: bool) -> tuple[list[str], dict]:
    from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

    batches = _batches(8, 1, device)
    torch.manual_seed(0)
    policy = AvoidEverythingPolicy(_config(device, quick, deterministic=True)).to(device).eval()
    results, actions = {}, {}
    for precision in ("float32", "bfloat16"):
        policy.config.inference_precision = precision
        for b in batches[:2]:
            policy.select_action(b)
        times, acts = [], []
        for _ in range(3):
            for b in batches:
                _sync(device)
                t0 = time.perf_counter()
                acts.append(policy.select_action(b))
                _sync(device)
                times.append(time.perf_counter() - t0)
        results[precision], actions[precision] = float(np.median(times) * 1e3), torch.cat(acts)
    diff = float((actions["bfloat16"] - actions["float32"]).abs().max())
    params = sum(p.numel() for p in policy.parameters()) / 1e6
    rows = [
        f"| fp32 | {results['float32']:.1f} | 1.00x | |",
        f"| bf16 (`inference_precision=bfloat16`) | {results['bfloat16']:.1f} |"
        f" {results['float32'] / results['bfloat16']:.2f}x | {diff:.1e} |",
    ]
    header = [
        f"Full-size step ({params:.1f} M parameters), `select_action` at batch 1, median of 8 inputs × 3:",
        "",
        "| precision | ms per step | speed-up | max abs action difference from fp32, rad |",
        "|---|---|---|---|",
    ]
    return header + rows, {"step_ms": results, "bf16_action_diff_rad": diff, "parameters_m": params}


def training_rate(device: str, quick: bool, batch: int, steps: int = 10) -> tuple[list[str], dict]:
    from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

    batches = _batches(steps + 2, batch, device, seed=1)
    torch.manual_seed(0)
    policy = AvoidEverythingPolicy(_config(device, quick)).to(device).train()
    opt = torch.optim.AdamW(policy.parameters(), lr=5e-5, betas=(0.9, 0.95), weight_decay=1e-4)
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    times, losses = [], []
    for i, b in enumerate(batches):
        _sync(device)
        t0 = time.perf_counter()
        loss, _ = policy(b)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        _sync(device)
        if i >= 2:  # warm-up: cuDNN/cuBLAS plans, the allocator
            times.append(time.perf_counter() - t0)
        losses.append(float(loss.detach()))
    rate = batch / float(np.median(times))
    peak = torch.cuda.max_memory_allocated() / 2**30 if device.startswith("cuda") else float("nan")
    rows = [
        f"Training the paper preset's network (batch {batch}, AdamW, clip 1.0): **{rate:,.0f} samples/s**"
        f" ({rate / batch:.2f} steps/s), peak memory {peak:.2f} GiB; loss {losses[0]:.3f} → {losses[-1]:.3f}"
        f" over {len(losses)} steps.",
    ]
    return rows, {"samples_per_s": rate, "peak_memory_gib": peak, "batch": batch}


def _env() -> dict:
    return {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}


def generate(work: Path, quick: bool) -> tuple[list[str], Path]:
    root = work / "gpu_check_data"
    scenes = 4 if quick else 200
    workers = max(1, (os.cpu_count() or 1) - 1)
    cmd = [sys.executable, "-m", "dataset_builders.generate", "--family", "tabletop,cubby", "--num-scenes", str(scenes)]
    cmd += ["--problems-per-scene", "4", "--workers", str(workers), "--root", str(root), "--repo-id", "local/gpu_check"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=400)
    seconds = time.perf_counter() - t0
    if r.returncode:
        raise RuntimeError(f"generation failed: {r.stderr[-1500:]}")
    stats = json.loads((root / "meta" / "avoid_everything.json").read_text())["statistics"]
    return [
        f"Generated {scenes} tabletop + cubby scenes on {workers} workers in {seconds:.0f} s:"
        f" {stats['solved']}/{stats['problems']} problems solved."
    ], root


def train(root: Path, work: Path, device: str, quick: bool, seconds: float, steps_per_s: float) -> list[str]:
    steps = max(4, int(seconds * steps_per_s * 0.8))
    out = work / "gpu_check_train"
    exe = Path(sys.executable).with_name("lerobot-train")
    args = [f"--config_path={ROOT / 'configs' / 'train_paper.json'}", "--dataset.repo_id=local/gpu_check"]
    args += [f"--dataset.root={root}", f"--policy.device={device}", f"--steps={steps}", f"--output_dir={out}"]
    args += [f"--save_freq={steps}", "--log_freq=20", "--num_workers=4"]
    if quick:
        args += ["--batch_size=4", *(f"--policy.{k}={json.dumps(v).replace(' ', '')}" for k, v in TINY.items())]
    t0 = time.perf_counter()
    r = subprocess.run([str(exe), *args], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=seconds + 240)
    wall = time.perf_counter() - t0
    if r.returncode:
        raise RuntimeError(f"lerobot-train failed: {r.stderr[-1500:]}")
    losses = [float(x) for x in re.findall(r"loss:([0-9.]+)", r.stdout + r.stderr)]
    loss = f"loss {losses[0]:.3f} → {losses[-1]:.3f}" if losses else "no loss logged"
    return [
        f"`lerobot-train --config_path=configs/train_paper.json` for {steps} steps on that dataset: {wall:.0f} s"
        f" with start-up, {loss}; the checkpoint is in `{out.name}/checkpoints/`."
    ]


def cuda_tests() -> list[str]:
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-m", "cuda", "tests/test_cuda.py", "-p", "no:cacheprovider"],
        cwd=ROOT,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    last = (r.stdout.strip().splitlines() or ["(no output)"])[-1]
    return [f"CUDA tests (`pytest -m cuda tests/test_cuda.py`): {last}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--quick", action="store_true", help="toy sizes: a check of this script, on any device")
    ap.add_argument("--train-seconds", type=float, default=180.0)
    ap.add_argument("--work", type=Path, default=Path(os.environ.get("OUT", ROOT / "outputs" / "gpu_check")))
    args = ap.parse_args()
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("gpu_check: no CUDA device here (torch.cuda.is_available() is False): nothing to check")
        return
    args.work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.device.startswith("cuda"):
        props = torch.cuda.get_device_properties(0)
        device_line = f"{props.name}, {props.total_memory / 2**30:.0f} GiB, CUDA {torch.version.cuda}"
    else:
        device_line = f"{args.device} (no GPU: `--device {args.device}`{' --quick' if args.quick else ''})"
    print(f"device: {device_line}", flush=True)
    md = [
        "## GPU check (`bash benchmarks/gpu_check.sh`)",
        "",
        f"Device: {device_line}; host: {machine()}.{' Toy sizes (`--quick`).' if args.quick else ''}",
        "",
    ]
    report: dict = {"device": device_line, "quick": args.quick}
    steps = [("cuda tests", lambda: (cuda_tests(), {}))] if args.device.startswith("cuda") else []
    steps += [
        ("step", lambda: step_latency(args.device, args.quick)),
        ("training", lambda: training_rate(args.device, args.quick, 4 if args.quick else 50)),
    ]
    for name, fn in steps:
        lines, data = fn()
        report[name] = data
        md += [*lines, ""]
        print("\n".join(lines), flush=True)
    lines, root = generate(args.work, args.quick)
    md += [*lines, ""]
    print("\n".join(lines), flush=True)
    rate = report["training"]["samples_per_s"] / report["training"]["batch"]
    lines = train(root, args.work, args.device, args.quick, args.train_seconds, rate)
    md += [*lines, "", f"The whole check took {time.perf_counter() - t0:.0f} s."]
    print("\n".join(lines), flush=True)
    if not args.quick:  # toy sizes are a check of the script, not figures
        write_section("gpu", "\n".join(md))
    (args.work / "gpu_check.json").write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
