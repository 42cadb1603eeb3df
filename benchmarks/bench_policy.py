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
from unittest import mock

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import cpu_preset_overrides, former_module, machine, rate, write_section  # noqa: E402

import lerobot_avoid_everything.collision.batched as batched  # noqa: E402
import lerobot_avoid_everything.policy.modeling_avoid_everything as modeling  # noqa: E402
import lerobot_avoid_everything.policy.network as network  # noqa: E402
from lerobot_avoid_everything.policy import point_ops  # noqa: E402
from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig  # noqa: E402
from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy  # noqa: E402
from lerobot_avoid_everything.policy.point_ops import gather_points  # noqa: E402
from lerobot_avoid_everything.scenes import sample_scene_and_problems  # noqa: E402


def _grouped_forward(fold_per_call: bool):
    """`SetAbstraction.forward` as it was: the MLP over the grouped `(B·M·K, C + 3)` input, BatchNorm unfused
    or folded again at every call."""

    def forward(self, xyz, features, random_start):
        num_centres = max(1, int(round(xyz.shape[1] * self.ratio)))
        centres = gather_points(xyz, network.farthest_point_sample(xyz, num_centres, random_start))
        nbr = network.ball_query(xyz, centres, self.radius, self.max_neighbors)
        offsets = (gather_points(xyz, nbr) - centres[:, :, None]) / self.radius
        grouped = torch.cat([gather_points(features, nbr), offsets], dim=-1)
        mlp = network.fold_batchnorm(self.mlp) if fold_per_call and not self.training else self.mlp
        x = mlp(grouped.reshape(-1, grouped.shape[-1]))
        return centres, x.reshape(*nbr.shape, -1).amax(dim=2)

    return forward


# The collision loss before it skipped the scene rows that are padding in every scene of the batch.
FORMER_SDF = "a6b2094"


# The path before the layers ran once per distinct neighbour, the one-GEMM robot points and the compiled SDF.
FORMER_ROWS = "382874f"
# The commit from which the last encoder layer runs for the action token only.
ACTION_TOKEN = "4d554c8"


def former_loss():
    """The loss's `scene_sdf` as of commit `FORMER_SDF` (every padding row measured, then masked)."""
    old_sdf = former_module("lerobot_avoid_everything/geometry/sdf.py", FORMER_SDF, "former_sdf")
    return mock.patch.object(modeling, "scene_sdf", old_sdf.scene_sdf)


def _per_link_points(T_base_links, which="robot", rows=None):
    """Robot points moved as in commit `FORMER_ROWS` (a matmul per link), then the rows."""
    old = former_module("lerobot_avoid_everything/robot/points.py", FORMER_ROWS, "former_rows_points")
    groups = old._grouped(which, str(T_base_links.device), T_base_links.dtype)
    moved = torch.cat([old.transform_points(T_base_links[:, lid], pts) for lid, pts in groups], dim=1)
    return moved if rows is None else moved.index_select(1, rows)


def _every_token_last_layer(layer, seq):
    """The last encoder layer over every token, as before commit `ACTION_TOKEN` (the head reads row -1)."""
    return layer(seq)[:, -1]


def every_token():
    """The current path with the last encoder layer run for every token."""
    return mock.patch.object(network, "_action_token_layer", _every_token_last_layer)


@contextlib.contextmanager
def former_rows():
    """The optimised path of commit `FORMER_ROWS`: the set abstraction's layers over every padded (centre,
    neighbour) row, robot points moved per link, the collision loss as torch expressions."""
    old_network = former_module("lerobot_avoid_everything/policy/network.py", FORMER_ROWS, "former_rows_network")
    old_sdf = former_module("lerobot_avoid_everything/geometry/sdf.py", FORMER_ROWS, "former_rows_sdf")
    with (
        mock.patch.object(network.SetAbstraction, "_pool", old_network.SetAbstraction._pool),
        mock.patch.multiple(modeling, scene_sdf=old_sdf.scene_sdf, points_at_link_poses=_per_link_points),
        mock.patch.object(batched, "scene_sdf", old_sdf.scene_sdf),  # the evaluation's collision checks
        every_token(),
    ):
        yield


@contextlib.contextmanager
def _patched(set_abstraction_forward, fps=None, ball_query=None):
    with (
        mock.patch.object(network.SetAbstraction, "forward", set_abstraction_forward),
        mock.patch.multiple(
            network,
            farthest_point_sample=fps or network.farthest_point_sample,
            ball_query=ball_query or network.ball_query,
        ),
        # The model itself, not the folded copy: autocast casts the weights at every call.
        mock.patch.object(AvoidEverythingPolicy, "_inference_model", lambda self: self.model),
        former_loss(),
        mock.patch.object(modeling, "points_at_link_poses", _per_link_points),
        every_token(),
    ):
        yield


def straightforward():
    """The plain-torch fp32 forms: exact FPS loop, distance-matrix ball query, grouped MLP with BatchNorm, the
    collision loss over every padding row."""

    def fps(points, n, random_start=False):
        B, N, _ = points.shape
        start = torch.randint(0, N, (B,)) if random_start else torch.zeros(B, dtype=torch.long)
        return point_ops._fps_torch(points.detach(), n, start)

    def ball(p, c, r, k):
        return point_ops._ball_query_torch(p.detach(), c.detach(), r, k, 512)

    return _patched(_grouped_forward(fold_per_call=False), fps, ball)


def former():
    """The optimised path before the per-point first layer and the inference copy: QuickFPS and the numba ball
    query, the grouped MLP with BatchNorm folded at each call, weights cast to bf16 by autocast at each call, the
    collision loss over every padding row."""
    return _patched(_grouped_forward(fold_per_call=True))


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
    paths = (
        (
            "straightforward fp32 (torch FPS loop, distance-matrix ball query, grouped MLP, unfused BN), baseline",
            fp32,
            straightforward,
        ),
        ("former optimised fp32 (QuickFPS, numba ball query, grouped MLP, BN folded per call)", fp32, former),
        ("former optimised + bf16 autocast (weights cast per call)", bf16, former),
        (
            f"former optimised fp32 ({FORMER_ROWS}: first layer per point, folded copy, every padded row)",
            fp32,
            former_rows,
        ),
        (f"optimised fp32, every token through the last encoder layer (before {ACTION_TOKEN})", fp32, every_token),
        (
            "optimised fp32 (layers once per distinct neighbour, last layer for the action token)",
            fp32,
            contextlib.nullcontext,
        ),
        (
            "optimised + bf16 (`inference_precision=bfloat16`: bf16 weight copy, fp32 first layers)",
            bf16,
            contextlib.nullcontext,
        ),
    )
    measured = []
    for label, policy, ctx in paths:
        with ctx():
            ms = median_ms(policy.select_action, obs)
            actions = torch.cat([policy.select_action(b) for b in obs])
        measured.append((label, ms, actions))
    base_ms, reference = measured[0][1], measured[5][2]
    q = torch.cat([b["observation.state"] for b in obs])
    rows = [
        f"| {label} | {ms:.1f} | {base_ms / ms:.2f}x | {(actions - reference).abs().max().item():.1e} |"
        for label, ms, actions in measured
    ]
    # The straightforward path picks another (equally farthest-first) FPS set, so its actions differ more.
    step = (reference - q).abs().max().item()
    faster = "float32" if measured[5][1] <= measured[6][1] else "bfloat16"
    return [*rows, f"| (largest joint step in these actions: {step:.3f} rad; untrained weights) | | | |"], faster


def profile_step(batches: list[dict], precision: str, top: int = 12) -> list[str]:
    """Operators of the full-size `select_action` at batch 1, by self CPU time (torch.profiler)."""
    from torch.profiler import ProfilerActivity, profile

    inputs, outputs = features(cloud=4096)
    torch.manual_seed(0)
    cfg = AvoidEverythingConfig(
        input_features=inputs,
        output_features=outputs,
        device="cpu",
        deterministic=True,
        inference_precision=precision,
    )
    policy = AvoidEverythingPolicy(cfg).eval()
    obs = [{k: v for k, v in b.items() if k != "action"} for b in batches]
    for b in obs[:2]:
        policy.select_action(b)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for b in obs:
            policy.select_action(b)
    events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in events)
    return [
        f"| `{e.key}` | {e.self_cpu_time_total / len(obs) / 1000:.2f} | {100 * e.self_cpu_time_total / total:.1f} % |"
        f" {e.count // len(obs)} |"
        for e in events[:top]
    ]


def compute_bound(batches: list[dict], precision: str) -> list[str]:
    """The full-size step's matrix FLOPs (torch's FLOP counter) against this machine's rate for a 1024-cubed
    GEMM at each precision: about the least time any implementation of these layers could take here."""
    from torch.utils.flop_counter import FlopCounterMode

    inputs, outputs = features(cloud=4096)
    cfg = AvoidEverythingConfig(input_features=inputs, output_features=outputs, device="cpu", deterministic=True)
    policy = AvoidEverythingPolicy(cfg).eval()
    obs = {k: v for k, v in batches[0].items() if k != "action"}
    policy.select_action(obs)
    # The encoder layers' inference fast path is one fused operator that the counter does not see into.
    fastpath = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with FlopCounterMode(display=False) as counter:
            policy.select_action(obs)
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)
    gflop = counter.get_total_flops() / 1e9
    rows = []
    n = 1024  # bf16 GEMMs without a matrix unit run at ~1 GFLOP/s here: a larger one takes minutes
    for dtype in (torch.float32, torch.bfloat16):
        a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
        per_second = rate(lambda a=a, b=b: torch.mm(a, b), 1, min_seconds=2.0, warmup=1)
        peak = 2 * n**3 * per_second / 1e9
        mark = " (the step's)" if str(dtype).endswith(precision) else ""
        rows.append(
            f"| {str(dtype).removeprefix('torch.')}{mark} | {gflop:.2f} | {peak:,.1f} | {1000 * gflop / peak:,.1f} |"
        )
    return rows


def _memory_probe(B: int, checkpoint: bool, path: int) -> None:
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

    def step() -> None:  # as lerobot-train's `update_policy`: the step's graph is gone when it returns
        loss, _ = policy(batch)
        loss.backward()

    with (contextlib.nullcontext, straightforward, former_rows)[path]():
        t0 = time.perf_counter()
        for _ in range(2):
            step()
    print(json.dumps({"rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, "s": time.perf_counter() - t0}))


def bench_memory(small: int = 2, large: int = 8) -> list[str]:
    """Training memory per sample: the slope of the peak resident set between two batch sizes (fresh processes),
    so it counts everything a training step holds per sample (activations, temporaries), not the weights."""
    import subprocess

    rows = []
    for label, ckpt, path in (
        ("straightforward fp32, baseline", False, 1),
        (f"former optimised fp32 ({FORMER_ROWS}, every padded row)", False, 2),
        (f"former optimised fp32 ({FORMER_ROWS}) + `checkpoint_point_encoder=true`", True, 2),
        ("optimised fp32 (layers once per distinct neighbour)", False, 0),
        ("optimised fp32 + `checkpoint_point_encoder=true`", True, 0),
    ):
        probe = {}
        for B in (small, large):
            cmd = [sys.executable, __file__, "--memory-probe", str(B), str(int(ckpt)), str(path)]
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
    for label, ctx in (
        ("straightforward fp32, baseline", straightforward),
        ("former optimised (grouped MLP)", former),
        (f"former optimised ({FORMER_ROWS}: every padded row, per-link points, torch collision loss)", former_rows),
        (
            "optimised (layers once per distinct neighbour, one-GEMM points, compiled collision loss)",
            contextlib.nullcontext,
        ),
    ):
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


def bench_rollouts(precision: str, n: int = 8) -> list[str]:
    """Full-size rollouts through the evaluation runner (fully observed, 70 steps, `n` problems in one batch),
    untrained weights (every episode runs all its steps): problems per minute, `former_rows` and optimised."""
    import tempfile

    from bench_eval import throughput
    from lerobot.policies.factory import make_pre_post_processors

    inputs, outputs = features()
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / precision
        cfg = AvoidEverythingConfig(
            input_features=inputs, output_features=outputs, device="cpu", inference_precision=precision
        )
        AvoidEverythingPolicy(cfg).save_pretrained(ckpt)
        for processor in make_pre_post_processors(cfg):
            processor.save_pretrained(ckpt)
        rates = []
        for ctx in (former_rows, contextlib.nullcontext):
            with ctx():
                rates.append(throughput(ckpt, n, Path(tmp) / f"eval_{len(rates)}"))
    return [f"| {precision} | {rates[0]:.1f} | {rates[1]:.1f} | {rates[1] / rates[0]:.2f}x |"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--latency-samples", type=int, default=8)
    ap.add_argument("--memory-probe", nargs=3, type=int, metavar=("B", "CHECKPOINT", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_probe:
        _memory_probe(args.memory_probe[0], bool(args.memory_probe[1]), args.memory_probe[2])
        return
    batches = cubby_batches(max(32, args.latency_samples))
    latency, faster = bench_latency(batches[: args.latency_samples])
    prof = profile_step(batches[: args.latency_samples], faster)
    bound = compute_bound(batches, faster)
    memory = bench_memory()
    training = bench_training_rate(batches)
    rollouts = bench_rollouts(faster)
    md = f"""## Policy: inference latency, training memory, CPU-preset training rate

Machine: {machine()}. Command: `python benchmarks/bench_policy.py --latency-samples {args.latency_samples}`.
Inputs come from sampled cubby scenes (4,096-point obstacle clouds from their surfaces for inference, the
scene primitives for training). Baseline: the straightforward fp32 implementation on the same weights, in
the same process.

Full-size model (paper defaults, 25.8 M parameters), one `select_action` at batch 1, median over
{args.latency_samples} inputs × 3 (goal: ≤ 25 ms; bf16 allowed while the action stays within 1e-3 rad of fp32):

| path | ms per step | speed-up | max abs action difference from optimised fp32, rad |
|---|---|---|---|
{chr(10).join(latency)}

Profile of the optimised step at the faster precision on this machine ({faster}; torch.profiler, per step, the
{args.latency_samples} inputs above):

| operator | self ms per step | share | calls per step |
|---|---|---|---|
{chr(10).join(prof)}

What this machine allows: the step's matrix work (torch's FLOP counter over one full-size `select_action`)
divided by the rate of a 1024 × 1024 × 1024 GEMM on the same threads, the least time any implementation of
these layers could take here (the goal is 25 ms):

| precision | step GFLOP | GEMM GFLOP/s on this machine | least ms per step |
|---|---|---|---|
{chr(10).join(bound)}

Full-size training: memory per sample (slope of the peak resident set of a forward + backward between
batch 2 and batch 8, fresh processes; goal ≤ 0.15 GB), and forward + backward time per sample at batch 8:

| path | GB per sample | vs baseline | ms per sample |
|---|---|---|---|
{chr(10).join(memory)}

CPU preset (`configs/train_cpu.json`), batch 32, forward + backward + AdamW step:

| path | training samples/s | vs baseline |
|---|---|---|
{chr(10).join(training)}

Full-size rollouts in the evaluation runner at the faster precision (fully observed, 70-step protocol, 8 problems
in one batch, untrained weights so that every episode runs all 70 steps; goal ≥ 30 problems per minute):

| inference precision | former optimised ({FORMER_ROWS}), problems / minute | optimised, problems / minute | speed-up |
|---|---|---|---|
{chr(10).join(rollouts)}
"""
    write_section("policy", md)
    print(md)


if __name__ == "__main__":
    main()
