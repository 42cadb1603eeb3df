"""Control-loop tick latency, camera to command, on this CPU: the reach loop against a Franka protocol peer.

`python benchmarks/bench_real.py` rewrites the `real` section of benchmarks/RESULTS.md. Each variant runs
`real.reach`'s loop for `--seconds` at 25 Hz with `FrankaPanda` connected through franky to franka-sim (on
127.0.0.4) and a 640x480 depth camera replaying a rendered cubby frame from its own thread, as a RealSense
delivers frames: camera = joint read + newest depth frame, cloud = back-projection, workspace crop, robot
self-filter and downsampling to 4,096 points, model = the policy's `select_action` with its processors, send =
the safety checks and the franky command. Weights are untrained (latency does not depend on them). The
baseline, in the same process, is the full-size fp32 model on the former optimised path
(`bench_policy.former_rows`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import cpu_preset_overrides, machine, write_section  # noqa: E402

HOST = "127.0.0.4"


def save_policy(out: Path, overrides: dict) -> Path:
    """An untrained policy with its LeRobot processors, saved like a training checkpoint."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
    from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

    inputs = {
        "observation.state": PolicyFeature(FeatureType.STATE, (7,)),
        "observation.target": PolicyFeature(FeatureType.STATE, (7,)),
        "observation.goal": PolicyFeature(FeatureType.STATE, (7,)),  # the goal token reads it
        "observation.environment_state": PolicyFeature(FeatureType.ENV, (4096, 3)),
    }
    outputs = {"action": PolicyFeature(FeatureType.ACTION, (7,))}
    torch.manual_seed(0)
    cfg = AvoidEverythingConfig(input_features=inputs, output_features=outputs, device="cpu", **overrides)
    policy = AvoidEverythingPolicy(cfg)
    policy.save_pretrained(out)
    pre, post = make_pre_post_processors(cfg)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return out


def camera_files(root: Path):
    from lerobot_avoid_everything.real.cameras import render_depth_frame
    from lerobot_avoid_everything.real.cloud import save_calibrations
    from lerobot_avoid_everything.real.config_franka_panda import HOME_Q
    from lerobot_avoid_everything.sim.env import sample_problem

    problem = sample_problem("cubby", np.random.default_rng(0))
    depth, calib = render_depth_frame(problem.cuboids, problem.cylinders, np.asarray(HOME_Q))
    np.save(root / "front.npy", depth)
    save_calibrations(root / "cams.json", {"front": calib})
    return root / "front.npy", root / "cams.json", problem.target


def run_variant(policy_dir: Path, files, seconds: float) -> dict:
    from lerobot_avoid_everything.real.cameras import ReplayDepthCameraConfig
    from lerobot_avoid_everything.real.config_franka_panda import FrankaPandaConfig
    from lerobot_avoid_everything.real.reach import ReachConfig, run

    depth_file, calib_file, target = files
    robot = FrankaPandaConfig(
        id="bench",
        fci_ip=HOST,
        realtime=False,
        calibration_file=calib_file,
        cameras={"front": ReplayDepthCameraConfig(depth_file=depth_file, fps=30)},
        # The default watchdog (0.2 s) would stop the full model on its first tick; here every tick is to be
        # measured, so it gets the largest age the config accepts.
        max_input_age_s=1.0,
    )
    cfg = ReachConfig(policy_path=str(policy_dir), target=list(map(float, target)), timeout_s=seconds, robot=robot)
    return run(cfg)["summary"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args()

    from lerobot_avoid_everything.real.sim_peer import FrankaSimPeer

    work = Path(tempfile.mkdtemp(prefix="bench_real_"))
    files = camera_files(work)
    from bench_policy import FORMER_ROWS, former_rows

    full = save_policy(work / "full", {})
    variants = {
        f"full model, fp32, former path ({FORMER_ROWS}, baseline)": (full, former_rows),
        "full model, fp32": (full, contextlib.nullcontext),
        "full model, bf16 autocast": (
            save_policy(work / "full_bf16", {"inference_precision": "bfloat16"}),
            contextlib.nullcontext,
        ),
        "CPU preset, fp32": (save_policy(work / "cpu", cpu_preset_overrides()), contextlib.nullcontext),
    }
    results = {}
    with FrankaSimPeer(HOST):
        for name, (path, path_ctx) in variants.items():
            print(f"== {name}", flush=True)
            with path_ctx():
                results[name] = run_variant(path, files, args.seconds)
            print(json.dumps(results[name].get("latency_ms", {}).get("tick", "no tick")), flush=True)

    base = next(iter(results.values()))["latency_ms"]["tick"]["mean"]
    new = results["full model, fp32"]["latency_ms"]["tick"]["mean"]
    rows = []
    for name, s in results.items():
        if "latency_ms" not in s:  # e.g. bf16 without a matrix unit: slower than the watchdog's largest bound
            rows.append(f"| {name} | stopped on its first tick by the watchdog (input older than 1 s) | | | | | | | |")
            continue
        lat = s["latency_ms"]
        cells = " | ".join(f"{lat[k]['mean']:.1f} / {lat[k]['p95']:.1f}" for k in ("camera", "cloud", "model", "send"))
        rows.append(
            f"| {name} | {cells} | {lat['tick']['mean']:.1f} / {lat['tick']['p95']:.1f} | "
            f"{base / lat['tick']['mean']:.2f}x | {1e3 / lat['tick']['mean']:.1f} | {s['achieved_rate_hz']:.1f} |"
        )
    full_hz = 1e3 / new
    md = f"""## real

Machine: {machine()}. Command: `python benchmarks/bench_real.py --seconds {args.seconds:g}`.

The reach loop (`python -m lerobot_avoid_everything.real.reach`) at a 25 Hz target against franka-sim through
franky, 640x480 replayed depth frame, cloud of 4,096 points, untrained weights. Mean / p95 per stage (ms);
"speed-up" is the mean tick against the full fp32 model's on the former path (`bench_policy.former_rows`, the
same process); "Hz" is 1000 / mean tick (what the stages allow) and the rate the paced loop achieved.

| variant | camera | cloud | model | send | tick | speed-up | Hz (tick) | Hz (achieved) |
|---|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}

Goal: the full model at ≥ 25 Hz camera to command on this 2-core machine. **{"Met" if full_hz >= 25 else "Not met"}**:
the full model's tick allows {full_hz:.1f} Hz in fp32; the model stage dominates (see the `policy` section for
where its time goes). Camera and send are small because the camera publishes from its own thread and franky
streams targets asynchronously; a real RealSense adds its own exposure and USB latency before the frame exists.
franka-sim's 1 kHz physics and libfranka's 1 kHz control thread run on the same 2 cores here, so the model is
slower in this loop than alone (`policy` section); with the arm, only libfranka's thread stays on this machine.
"""
    write_section("real", md)
    print(md)


if __name__ == "__main__":
    main()
