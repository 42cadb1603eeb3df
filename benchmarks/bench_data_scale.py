"""Datasets at the paper's scale: `python benchmarks/bench_data_scale.py [--scenes 300,1200,4800] [--workers 2]`.

Rewrites the `data_scale` section of benchmarks/RESULTS.md with:
- builds of `--scenes` (tabletop and cubby, 4 problems per scene, `--workers` local processes), each in a fresh
  process: planning time (until the last shard was planned), the driver's writing time (reading each shard and
  writing it into the dataset), wall time, the driver's peak resident memory, episodes/s;
- one build on a two-node Ray cluster on this machine (a head with no CPU, a worker node with `--workers`), as
  the tests start it;
- the writer alone on the same episodes, in one process: LeRobot's `add_frame` path (the former writer) and the
  dataset stream, each timed on the same episodes;
- the projection, from those rates, of a 3.27 M-episode build on 1, 10 and 100 planning nodes;
- the training side on the largest build: LeRobotDataset + DataLoader samples/s (as `lerobot-train` reads it,
  0 and 2 workers), and the NaN check at start-up (`frames.check_all_finite`), trusting the writer's file table
  and reading every file.

`--writer-only SHARD_FOLDER` instead rewrites `data_scale_writer`: the stream against its former version on one
build's saved shards, in one process.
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
from _results import former_module, machine, write_section  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PAPER_EPISODES = 3_270_000
PROBLEMS_PER_SCENE = 4


def _one_build(root: str, scenes: int, workers: int, ray_address: str | None, overwrite: bool) -> None:
    """Run in a fresh process: one build (with `overwrite`, of a root whose shards are all planned: the writing
    alone), its timing as JSON on the last line of stdout."""
    from lerobot_avoid_everything.data.generation import GenerationConfig, build

    cfg = GenerationConfig(family="tabletop,cubby", num_scenes=scenes, problems_per_scene=PROBLEMS_PER_SCENE)
    timing: dict = {}
    summary = build(
        cfg,
        Path(root),
        "local/scale",
        workers=workers,
        use_ray=ray_address is not None,
        ray_address=ray_address,
        progress=False,
        overwrite=overwrite,
        timing=timing,
    )
    timing["solved"] = summary["statistics"]["solved"]
    print(json.dumps(timing))


def build_in_process(
    root: Path, scenes: int, workers: int, ray_address: str | None = None, overwrite: bool = False
) -> dict:
    cmd = [sys.executable, __file__, "--one-build", str(root), str(scenes), str(workers), str(int(overwrite))]
    if ray_address:
        cmd.append(ray_address)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if out.returncode:
        raise RuntimeError(out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def _ray_cluster_build(root: Path, scenes: int, workers: int) -> dict:
    """The same build on a real two-node cluster on this machine: every shard through Ray's object store."""
    import socket

    ray = str(Path(sys.executable).with_name("ray"))
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    common = ["--node-ip-address=127.0.0.1", "--disable-usage-stats"]
    try:
        for cmd in (
            [ray, "start", "--head", f"--port={port}", "--num-cpus=0", "--include-dashboard=false", *common],
            [ray, "start", f"--address=127.0.0.1:{port}", f"--num-cpus={workers}", *common],
        ):
            subprocess.run(cmd, env=env, check=True, capture_output=True, timeout=180)
        return build_in_process(root, scenes, workers, f"127.0.0.1:{port}")
    finally:
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True, timeout=120)


def writer_rates(shard_dir: Path, limit: int) -> dict:
    """The former writer (LeRobot's `add_frame` path) and the stream on the same `limit` episodes of a build's
    shards, statistics included for both (the stream's taken here, as the converter and DAgger take them)."""
    import numpy as np

    from lerobot_avoid_everything.data.generation import SHARDS, GenerationConfig, _episodes
    from lerobot_avoid_everything.data.stream import DatasetStream, prepare, write_by_add_frame

    cfg = GenerationConfig(**json.loads((shard_dir / "generation.json").read_text()))
    episodes = []
    for path in sorted(shard_dir.glob(SHARDS)):
        with np.load(path) as data:
            episodes += [_own(e) for e in _episodes(cfg, json.loads(str(data["records"])), data)]
        if len(episodes) >= limit:
            break
    episodes = episodes[:limit]
    for e in episodes:
        e.split = "train"
    out = {"episodes": len(episodes)}
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        write_by_add_frame(Path(tmp) / "add_frame", "local/w", episodes, 18, cfg.max_cuboids, cfg.max_cylinders)
        out["add_frame"] = len(episodes) / (time.perf_counter() - t)
        t = time.perf_counter()
        batch = prepare(episodes, 18, cfg.max_cuboids, cfg.max_cylinders)
        out["stats_per_s"] = len(episodes) / (time.perf_counter() - t)
        t = time.perf_counter()
        stream = DatasetStream(Path(tmp) / "stream", "local/w", 18, cfg.max_cuboids, cfg.max_cylinders)
        stream.append(batch)
        stream.close()
        out["stream_placing"] = len(episodes) / (time.perf_counter() - t)
    return out


FORMER_STREAM = "1b25d99"  # the stream before the task statistics were shared and the statistics reshaped


def writer_against_former(shard_dir: Path, repeats: int = 3) -> None:
    """The stream against the former one (`FORMER_STREAM`, imported from git) on the same saved shards, in one
    process, alternating: each one's shard statistics unstacked and its batches written, on one core. Rewrites
    RESULTS.md "data_scale_writer"."""
    import numpy as np

    from lerobot_avoid_everything.data import stream as current
    from lerobot_avoid_everything.data.generation import SHARDS, GenerationConfig, _episodes

    former = former_module("lerobot_avoid_everything/data/stream.py", FORMER_STREAM, "former_stream")
    cfg = GenerationConfig(**json.loads((shard_dir / "generation.json").read_text()))
    shards = []
    for path in sorted(shard_dir.glob(SHARDS)):
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        shards.append((arrays, _episodes(cfg, json.loads(str(arrays["records"])), arrays)))
    episodes = sum(len(e) for _, e in shards)
    times = {"current": [], "former": []}
    for _ in range(repeats):
        for name, module in (("current", current), ("former", former)):
            with tempfile.TemporaryDirectory() as tmp:
                t = time.process_time()
                batches = [
                    module.prepare(eps, 18, cfg.max_cuboids, cfg.max_cylinders, module.unstack_stats(arrays))
                    for arrays, eps in shards
                ]
                for b in batches:
                    b.splits = ["train"] * len(b.lengths)
                stream = module.DatasetStream(Path(tmp) / "d", "local/w", 18, cfg.max_cuboids, cfg.max_cylinders)
                for k in range(0, len(batches), 32):  # about the build's 256 episodes a write
                    stream.append(module.concat(batches[k : k + 32]))
                stream.close()
                times[name].append(time.process_time() - t)
    best = {k: min(v) for k, v in times.items()}
    md = f"""Machine: {machine()}. `python benchmarks/bench_data_scale.py --writer-only {shard_dir.name}` (the saved
shards of a build of {episodes:,} episodes, families tabletop and cubby). In one process, alternating, {repeats}
times each, best of each: the shards' statistics unstacked, their episodes prepared and written by the stream, as
the build's driver does after reading a shard, in CPU time on one core. Former: the stream at commit
{FORMER_STREAM}, imported from git.

| stream | CPU s | episodes/s |
|---|---|---|
| former ({FORMER_STREAM}) | {best["former"]:.2f} | {episodes / best["former"]:,.0f} |
| current | {best["current"]:.2f} | {episodes / best["current"]:,.0f} |

Current / former episodes/s: {best["former"] / best["current"]:.2f}x.
"""
    write_section("data_scale_writer", md)
    print(md)


def _own(e):
    """An episode whose arrays are copies (not views of a closed shard file)."""
    import numpy as np

    for k, v in vars(e).items():
        if isinstance(v, np.ndarray):
            setattr(e, k, np.array(v))
    return e


def training_side(root: Path) -> dict:
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.data.frames import check_all_finite

    out = {}
    t = time.perf_counter()
    check_all_finite(root)
    out["nan_check_trusted_s"] = time.perf_counter() - t
    files = sorted((root / "data").rglob("*.parquet"))
    stamps = {p: p.stat() for p in files}
    try:
        for p in files:  # a changed mtime: the writer's table no longer vouches for the file, so it is read
            os.utime(p, ns=(stamps[p].st_atime_ns, stamps[p].st_mtime_ns + 1))
        t = time.perf_counter()
        check_all_finite(root)
        out["nan_check_full_s"] = time.perf_counter() - t
    finally:
        for p, st in stamps.items():
            os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    out["data_mb"] = sum(p.stat().st_size for p in files) / 1024**2
    t = time.perf_counter()
    ds = LeRobotDataset("local/scale", root=root)
    out["open_s"] = time.perf_counter() - t
    out["frames"] = len(ds)
    for workers in (0, 2):
        loader = torch.utils.data.DataLoader(ds, batch_size=64, shuffle=True, num_workers=workers, drop_last=True)
        n, t0 = 0, time.perf_counter()
        for batch in loader:
            n += len(batch["action"])
            if time.perf_counter() - t0 > 10.0:
                break
        out[f"samples_per_s_{workers}"] = n / (time.perf_counter() - t0)
    return out


def _slope_kb(builds: list[dict]) -> float:
    """The driver's memory growth per episode between the two largest builds (past the first data file, whose row
    groups' metadata the writer holds until it closes: a fixed cost, not a per-episode one)."""
    small, big = sorted(builds, key=lambda b: b["episodes"])[-2:]
    return (
        1024 * (big["driver_peak_rss_mb"] - small["driver_peak_rss_mb"]) / max(big["episodes"] - small["episodes"], 1)
    )


def projection(builds: list[dict], writer_rate: float, workers: int) -> list[str]:
    """3.27 M episodes on nodes like this one: planning scales with the nodes' cores (each shard is independent),
    the driver writes on one core; the wall is the slower of the two."""
    big = max(builds, key=lambda b: b["episodes"])
    per_core = big["episodes"] / (big["planning_s"] * workers)  # episodes per core-second, statistics included
    slope = _slope_kb(builds) / 1024  # MB per episode
    rows = []
    for nodes in (1, 10, 100):
        plan = PAPER_EPISODES / (per_core * workers * nodes)
        write = PAPER_EPISODES / writer_rate
        wall = max(plan, write)
        memory = big["driver_peak_rss_mb"] + max(slope, 0.0) * (PAPER_EPISODES - big["episodes"])
        bound = "planning" if plan >= write else "the driver's writing"
        rows.append(
            f"| {nodes} | {nodes * workers} | {plan / 3600:,.1f} h | {write / 3600:,.1f} h | {wall / 3600:,.1f} h"
            f" ({bound}) | {memory / 1024:,.2f} GB |"
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", default="300,1200,4800")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ray-scenes", type=int, default=300)
    ap.add_argument("--writer-episodes", type=int, default=300)
    ap.add_argument("--keep", default=None, help="folder for the builds (default: a temporary one)")
    ap.add_argument("--render", default=None, help="only write the section again, from a run's results.json")
    ap.add_argument("--writer-only", default=None, help="a build's shard folder: the stream against the former one")
    args = ap.parse_args()
    if args.writer_only:
        writer_against_former(Path(args.writer_only))
        return
    if args.render:
        render(**json.loads(Path(args.render).read_text()))
        return
    tmp = Path(args.keep or tempfile.mkdtemp(prefix="bench_data_scale_"))
    builds = []
    for scenes in map(int, args.scenes.split(",")):
        root = tmp / f"scenes_{scenes}"
        if root.exists():
            raise SystemExit(f"{root} exists: remove it (a resumed build would not time its planning)")
        b = build_in_process(root, scenes, args.workers)
        b.update(scenes=scenes, root=str(root))
        # The same dataset written again from its saved shards: the writer alone, on one core, nothing planning.
        b["rewrite"] = build_in_process(root, scenes, args.workers, overwrite=True)
        builds.append(b)
        print(json.dumps(b), flush=True)
    ray = _ray_cluster_build(tmp / f"ray_{args.ray_scenes}", args.ray_scenes, args.workers)
    ray["scenes"] = args.ray_scenes
    print(json.dumps(ray), flush=True)
    first = Path(builds[0]["root"])
    writer = writer_rates(first.with_name(first.name + ".shards"), args.writer_episodes)
    print(json.dumps(writer), flush=True)
    train = training_side(Path(builds[-1]["root"]))
    print(json.dumps(train), flush=True)
    results = {"builds": builds, "ray": ray, "writer": writer, "train": train, "options": vars(args)}
    (tmp / "results.json").write_text(json.dumps(results, indent=1))
    render(**results)


def render(builds: list[dict], ray: dict, writer: dict, train: dict, options: dict) -> None:
    """The section, from the measurements."""
    args = argparse.Namespace(**options)

    def rewrite_row(b: dict) -> str:
        r = b["rewrite"]
        return (
            f"| {b['episodes']:,} | {r['writing_cpu_s']:.1f} s | {r['episodes'] / r['writing_cpu_s']:,.0f}"
            f" | {r['wall_s']:.1f} s | {r['driver_peak_rss_mb']:,.0f} MB |"
        )

    def row(label: str, b: dict) -> str:
        return (
            f"| {label} | {b['scenes']:,} | {b['episodes']:,} | {b['planning_s']:.0f} s | {b['writing_cpu_s']:.1f} s"
            f" | {b['wall_s']:.0f} s | {b['wall_s'] / b['planning_s']:.2f} | {b['driver_peak_rss_mb']:,.0f} MB"
            f" | {b['episodes'] / b['writing_cpu_s']:,.0f} | {b['episodes'] / b['wall_s']:.1f} |"
        )

    peaks = [b["driver_peak_rss_mb"] for b in builds]
    md = f"""Machine: {machine()}. `python benchmarks/bench_data_scale.py --scenes {args.scenes} --workers {args.workers}`.
Families tabletop and cubby, {PROBLEMS_PER_SCENE} problems per scene, default expert, 2 scenes per shard; each
build in a fresh process. Planning: until the last shard was planned (workers' clocks), the episodes'
LeRobot statistics included (taken in the worker). Writing: the driver's CPU time reading shards and writing them
(overlapped with the planning, on the same 2 cores). Writer rate: episodes / writing CPU time.

| build | scenes | episodes | planning | writing (driver CPU) | wall | wall / planning | driver peak RSS | writer episodes/s | episodes/s |
|---|---|---|---|---|---|---|---|---|---|
{chr(10).join(row(f"local, {args.workers} workers", b) for b in builds)}
{row(f"two-node Ray cluster ({args.workers} CPUs on the worker node)", ray)}

Driver peak memory, each build / the one before: {", ".join(f"{b / a:.2f}" for a, b in zip(peaks, peaks[1:], strict=False))}
(episodes {", ".join(f"{b['episodes'] / a['episodes']:.1f}x" for a, b in zip(builds, builds[1:], strict=False))}).

The same datasets written again from their saved shards (`--overwrite`: nothing to plan, the writer alone on one
core, its statistics as the workers took them):

| episodes | writing (CPU) | writer episodes/s | wall | driver peak RSS |
|---|---|---|---|---|
{chr(10).join(rewrite_row(b) for b in builds)}

The writers alone, on the same {writer["episodes"]} episodes of the first build (one process, one core):

| writer | episodes/s |
|---|---|
| LeRobot's `add_frame` + `save_episode` (the former writer) | {writer["add_frame"]:.1f} |
| episode statistics alone (`compute_episode_stats`; in the planning worker for generate) | {writer["stats_per_s"]:.0f} |
| the stream, statistics given (what the build's driver does) | {writer["stream_placing"]:.0f} |
| the stream with its statistics (the converter, a DAgger round) | {1 / (1 / writer["stats_per_s"] + 1 / writer["stream_placing"]):.0f} |

Projection to {PAPER_EPISODES / 1e6:.2f} M episodes on nodes like this one ({args.workers} cores each, the largest
build's planning rate per core, the largest rewrite's writer rate, memory extrapolated from the two largest builds' peaks: {_slope_kb(builds):.2f} kB
per episode):

| planning nodes | cores | planning | writing (driver) | wall | driver memory |
|---|---|---|---|---|---|
{chr(10).join(projection(builds, builds[-1]["episodes"] / builds[-1]["writing_cpu_s"], args.workers))}

Training side, on the largest build ({train["frames"]:,} frames, {train["data_mb"]:.0f} MB of data files):

| | |
|---|---|
| LeRobotDataset open | {train["open_s"]:.1f} s |
| DataLoader samples/s, batch 64, 0 workers | {train["samples_per_s_0"]:,.0f} |
| DataLoader samples/s, batch 64, 2 workers | {train["samples_per_s_2"]:,.0f} |
| NaN check at start-up, files the writer's table vouches for | {train["nan_check_trusted_s"]:.2f} s |
| NaN check at start-up, every file read | {train["nan_check_full_s"]:.1f} s |
"""
    write_section("data_scale", md)
    print(md)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--one-build":
        _one_build(
            sys.argv[2],
            int(sys.argv[3]),
            int(sys.argv[4]),
            sys.argv[6] if len(sys.argv) > 6 else None,
            bool(int(sys.argv[5])),
        )
    else:
        main()
