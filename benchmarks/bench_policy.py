"""Speed and memory of the Mπformer policy on this CPU: batch-1 step, training memory, CPU-preset training rate.

`python benchmarks/bench_policy.py` rewrites the `policy` section of benchmarks/RESULTS.md. The baseline,
run in the same process on the same weights and inputs, is the straightforward fp32 implementation: the
exact farthest-point loop in torch, the `(M, N)` distance-matrix ball query, and the set-abstraction MLPs
with BatchNorm as separate layers, keeping every activation for the backward pass.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import cpu_preset_overrides, machine, write_section  # noqa: E402

import lerobot_avoid_everything.policy.network as network  # noqa: E402
from lerobot_avoid_everything.policy import point_ops  # noqa: E402
from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig  # noqa: E402
from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy  # noqa: E402
from lerobot_avoid_everything.scenes import sample_scene_and_problems  # noqa: E402


@contextlib.contextmanager
def straightforward():
    """Swap the optimised point operators and the BatchNorm folding for their plain-torch fp32 forms."""
    saved = network.farthest_point_sample, network.ball_query, network._folded_mlp

    def fps(points, n, random_start=False):
        B, N, _ = points.shape
        start = torch.randint(0, N, (B,)) if random_start else torch.zeros(B, dtype=torch.long)
        return point_ops._fps_torch(points.detach(), n, start)

    network.farthest_point_sample = fps
    network.ball_query = lambda p, c, r, k: point_ops._ball_query_torch(p.detach(), c.detach(), r, k, 512)
    network._folded_mlp = lambda mlp, x: mlp(x)
    try:
        yield
    finally:
        network.farthest_point_sample, network.ball_query, network._folded_mlp = saved


def features(K: int = 40, M: int = 16, cloud: int | None = None) -> tuple[dict, dict]:
    from lerobot.configs.types import FeatureType, PolicyFeature

    inputs = {
        "observation.state": PolicyFeature(FeatureType.STATE, (7,)),
        "observation.target": PolicyFeature(FeatureType.STATE, (7,)),
    }
    if cloud:
        inputs["observation.environment_state"] = PolicyFeature(FeatureType.ENV, (cloud, 3))
    else:
        inputs["observation.scene.cuboids"] = PolicyFeature(FeatureType.STATE, (K, 10))
        inputs["observation.scene.cylinders"] = PolicyFeature(FeatureType.STATE, (M, 9))
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (7,))}


def cubby_batches(n: int, seed: int = 0) -> list[dict]:
    """`n` single-sample batches from sampled cubby scenes: start, target, scene arrays, a 4,096-point cloud."""
    from lerobot_avoid_everything.geometry import sample_scene_surface

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        scene, problems = sample_scene_and_problems("cubby", rng, 4)
        cub, cyl = (torch.as_tensor(a, dtype=torch.float32)[None] for a in scene.arrays(40, 16))
        cloud = sample_scene_surface(cub, cyl, 4096, torch.Generator().manual_seed(len(out)))
        for p in problems[: n - len(out)]:
            q = torch.as_tensor(p.start, dtype=torch.float32)[None]
            out.append(
                {
                    "observation.state": q,
                    "observation.target": torch.as_tensor(p.target_pose, dtype=torch.float32)[None],
                    "observation.scene.cuboids": cub,
                    "observation.scene.cylinders": cyl,
                    "observation.environment_state": cloud,
                    "action": q + 0.02 * torch.randn_like(q),
                }
            )
    return out


def median_ms(fn, batches: list[dict], repeats: int = 3) -> float:
    for b in batches[:2]:
        fn(b)
    times = []
    for _ in range(repeats):
        for b in batches:
            t0 = time.perf_counter()
            fn(b)
            times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1000)


def bench_latency(batches: list[dict]) -> list[str]:
    inputs, outputs = features(cloud=4096)
    torch.manual_seed(0)
    fp32 = AvoidEverythingPolicy(
        AvoidEverythingConfig(input_features=inputs, output_features=outputs, device="cpu", deterministic=True)
    ).eval()
    bf16 = AvoidEverythingPolicy(
        AvoidEverythingConfig(
            input_features=inputs,
            output_features=outputs,
            device="cpu",
            deterministic=True,
            inference_precision="bfloat16",
        )
    ).eval()
    bf16.load_state_dict(fp32.state_dict())
    obs = [{k: v for k, v in b.items() if k != "action"} for b in batches]
    with straightforward():
        base_ms = median_ms(fp32.select_action, obs)
        base_actions = torch.cat([fp32.select_action(b) for b in obs])
    fast_ms = median_ms(fp32.select_action, obs)
    fast_actions = torch.cat([fp32.select_action(b) for b in obs])
    bf16_ms = median_ms(bf16.select_action, obs)
    bf16_actions = torch.cat([bf16.select_action(b) for b in obs])
    q = torch.cat([b["observation.state"] for b in obs])
    step = (fast_actions - q).abs().max().item()
    # The optimised fp32 path picks another (equally farthest-first) FPS set, so its actions differ slightly too.
    d_fast = (fast_actions - base_actions).abs().max().item()
    d_bf16 = (bf16_actions - fast_actions).abs().max().item()
    return [
        f"| straightforward fp32 (torch FPS loop, distance-matrix ball query, unfused BN), baseline | {base_ms:.1f} | 1x | – |",
        f"| optimised fp32 (QuickFPS, numba ball query, folded BN, channels-last GEMMs) | {fast_ms:.1f} |"
        f" {base_ms / fast_ms:.2f}x | {d_fast:.1e} |",
        f"| optimised + bf16 autocast (`inference_precision=bfloat16`) | {bf16_ms:.1f} | {base_ms / bf16_ms:.2f}x |"
        f" {d_bf16:.1e} (vs optimised fp32) |",
        f"| (largest joint step in these actions: {step:.3f} rad; untrained weights) | | | |",
    ]


def _memory_probe(B: int, checkpoint: bool, baseline: bool) -> None:
    """Child process: two full-size training steps at batch `B`; prints the peak resident set in bytes."""
    import resource

    batches = cubby_batches(B)
    inputs, outputs = features()
    batch = {k: torch.cat([b[k] for b in batches]) for k in batches[0] if k != "observation.environment_state"}
    torch.manual_seed(0)
    policy = AvoidEverythingPolicy(
        AvoidEverythingConfig(
            input_features=inputs, output_features=outputs, device="cpu", checkpoint_point_encoder=checkpoint
        )
    ).train()
    with straightforward() if baseline else contextlib.nullcontext():
        t0 = time.perf_counter()
        for _ in range(2):
            loss, _ = policy(batch)
            loss.backward()
    print(json.dumps({"rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, "s": time.perf_counter() - t0}))


def bench_memory(small: int = 2, large: int = 8) -> list[str]:
    """Training memory per sample: the slope of the peak resident set between two batch sizes (fresh processes),
    so it counts everything a training step holds per sample (activations, temporaries), not the weights."""
    import subprocess

    rows = []
    for label, ckpt, base in (
        ("straightforward fp32, baseline", False, True),
        ("optimised fp32", False, False),
        ("optimised fp32 + `checkpoint_point_encoder=true`", True, False),
    ):
        probe = {}
        for B in (small, large):
            cmd = [sys.executable, __file__, "--memory-probe", str(B), str(int(ckpt)), str(int(base))]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
            probe[B] = json.loads(out.strip().splitlines()[-1])
        per_sample = (probe[large]["rss"] - probe[small]["rss"]) / (large - small) / 2**30
        ms = probe[large]["s"] / 2 / large * 1000
        rows.append((label, per_sample, ms))
    base = rows[0][1]
    return [f"| {label} | {gb:.3f} | {base / gb:.2f}x less | {ms:.0f} |" for label, gb, ms in rows]


def bench_training_rate(batches: list[dict], B: int = 32, steps: int = 10) -> list[str]:
    inputs, outputs = features()
    batch = {k: torch.cat([b[k] for b in batches[:B]]) for k in batches[0] if k != "observation.environment_state"}
    rows = []
    for label, ctx in (("straightforward fp32, baseline", straightforward), ("optimised", contextlib.nullcontext)):
        torch.manual_seed(0)
        cfg = AvoidEverythingConfig(
            input_features=inputs, output_features=outputs, device="cpu", **cpu_preset_overrides()
        )
        policy = AvoidEverythingPolicy(cfg).train()
        opt = cfg.get_optimizer_preset().build(policy.parameters())
        with ctx():
            for i in range(steps + 2):
                if i == 2:
                    t0 = time.perf_counter()
                loss, _ = policy(batch)
                opt.zero_grad()
                loss.backward()
                opt.step()
            rows.append((label, steps * B / (time.perf_counter() - t0)))
    base = rows[0][1]
    return [f"| {label} | {r:.0f} | {r / base:.2f}x |" for label, r in rows]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--latency-samples", type=int, default=8)
    ap.add_argument(
        "--memory-probe", nargs=3, type=int, metavar=("B", "CHECKPOINT", "BASELINE"), help=argparse.SUPPRESS
    )
    args = ap.parse_args()
    if args.memory_probe:
        _memory_probe(args.memory_probe[0], bool(args.memory_probe[1]), bool(args.memory_probe[2]))
        return
    batches = cubby_batches(max(32, args.latency_samples))
    latency = bench_latency(batches[: args.latency_samples])
    memory = bench_memory()
    rate = bench_training_rate(batches)
    md = f"""## Policy: inference latency, training memory, CPU-preset training rate

Machine: {machine()}. Command: `python benchmarks/bench_policy.py --latency-samples {args.latency_samples}`.
Inputs come from sampled cubby scenes (4,096-point obstacle clouds from their surfaces for inference, the
scene primitives for training). Baseline: the straightforward fp32 implementation on the same weights, in
the same process.

Full-size model (paper defaults, 25.8 M parameters), one `select_action` at batch 1, median over
{args.latency_samples} inputs × 3 (goal: ≤ 25 ms; bf16 allowed while the action stays within 1e-3 rad of fp32):

| path | ms per step | speed-up | max abs action difference, rad |
|---|---|---|---|
{chr(10).join(latency)}

Full-size training: memory per sample (slope of the peak resident set of a forward + backward between
batch 2 and batch 8, fresh processes; goal ≤ 0.15 GB), and forward + backward time per sample at batch 8:

| path | GB per sample | vs baseline | ms per sample |
|---|---|---|---|
{chr(10).join(memory)}

CPU preset (`configs/train_cpu.json`), batch 32, forward + backward + AdamW step:

| path | training samples/s | vs baseline |
|---|---|---|
{chr(10).join(rate)}
"""
    write_section("policy", md)
    print(md)


if __name__ == "__main__":
    main()
