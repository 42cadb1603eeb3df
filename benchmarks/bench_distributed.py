"""One process against two on this CPU, through LeRobot's own launch path: `python benchmarks/bench_distributed.py`.

`torchrun --standalone --nproc_per_node=N -m lerobot.scripts.lerobot_train` of the CPU preset on a generated
tabletop dataset, the same global batch (1 × 64 against 2 × 32, gloo), the same seed and steps; the cores are
shared out (one process: 2 threads; two: 1 thread each). Reported: training samples/s from LeRobot's own
per-update time (`updt_s`), and the loss each run logs, which should agree (the BatchNorm statistics are the
global batch's in both). Writes the "distributed" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import ROOT, machine, write_section  # noqa: E402

GLOBAL_BATCH, STEPS, LOG_FREQ = 64, 60, 10


def _dataset(tmp: Path) -> Path:
    from lerobot_avoid_everything.data.generation import GenerationConfig, build

    root = tmp / "data"
    cfg = GenerationConfig(family="tabletop", num_scenes=24, problems_per_scene=4, seed=2, expert={"time_limit": 0.5})
    build(cfg, root, "local/dist", workers=2, progress=False)
    return root


def _run(root: Path, out: Path, nproc: int) -> dict:
    threads = str(max(1, (os.cpu_count() or 2) // nproc))
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": threads}
    env["NUMBA_NUM_THREADS"] = threads
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}"]
    cmd += ["-m", "lerobot.scripts.lerobot_train", f"--config_path={ROOT / 'configs' / 'train_cpu.json'}"]
    cmd += ["--dataset.repo_id=local/dist", f"--dataset.root={root}", f"--output_dir={out}", "--seed=5"]
    cmd += [f"--batch_size={GLOBAL_BATCH // nproc}", f"--steps={STEPS}", f"--log_freq={LOG_FREQ}", "--num_workers=0"]
    cmd += [f"--save_freq={STEPS}", "--policy.input_noise_std=0", "--policy.dropout=0", "--policy.deterministic=true"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    log = r.stdout + r.stderr
    if r.returncode:
        raise RuntimeError(log[-3000:])
    effective = re.search(r"Effective batch size: (\d+) x (\d+) = (\d+)", log)
    updt = [float(x) for x in re.findall(r"updt_s:([0-9.]+)", log)]
    losses = [float(x) for x in re.findall(r"loss:([0-9.]+)", log)]
    return {
        "effective": effective.group(0) if effective else "?",
        "samples_per_s": GLOBAL_BATCH / float(np.median(updt[1:] or updt)),
        "losses": losses,
        "wall_s": wall,
    }


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        root = _dataset(tmp)
        runs = {n: _run(root, tmp / f"run{n}", n) for n in (1, 2)}
    base = runs[1]["samples_per_s"]
    rows = [
        f"| {n} × {GLOBAL_BATCH // n} | `{r['effective']}` | {r['samples_per_s']:.0f} | {r['samples_per_s'] / base:.2f}x"
        f" | {', '.join(f'{x:.3f}' for x in r['losses'])} | {r['wall_s']:.0f} |"
        for n, r in runs.items()
    ]
    md = "\n".join(
        [
            "## Several processes on this CPU (`benchmarks/bench_distributed.py`)",
            "",
            f"Machine: {machine()}. `torchrun --standalone --nproc_per_node=N -m lerobot.scripts.lerobot_train"
            f" --config_path=configs/train_cpu.json`, gloo, global batch {GLOBAL_BATCH}, {STEPS} steps, seed 5,"
            " deterministic forward, no input noise or dropout; the 2 cores shared out (1 process: 2 threads, 2"
            " processes: 1 each). Samples/s from LeRobot's per-update time; the loss is LeRobot's logged loss"
            f" (every {LOG_FREQ} steps), which the two runs should share: the same global batch and BatchNorm"
            " statistics.",
            "",
            "| processes × batch | LeRobot says | samples/s | ratio | loss at every log | wall s (with start-up) |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            "On 2 cores two processes cannot beat one that already uses both (the all-reduces are extra work); the"
            " point of the multi-process path is several GPUs or machines, where each process has its own device.",
        ]
    )
    write_section("distributed", md)
    print(md)
    print(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
