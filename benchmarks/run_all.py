"""Run every self-contained benchmark in this folder; each rewrites its own section of benchmarks/RESULTS.md.

The three that measure a trained run take its data and run folder as arguments and run on their own (the
README's CPU recipe makes both): `bench_learning.py --root <tabletop dataset>`, `bench_curve.py --run <run>
--dataset <dataset>` and `bench_shipped.py --run <run>`. `bench_faults.py --before <commit>` adds a former
commit's column to the bad-input drills; `gpu_check.sh` runs on a GPU.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHMARKS = [
    "bench_foundation.py",
    "bench_collision_model.py",
    "bench_data.py",
    "bench_data_scale.py",
    "bench_goal.py",
    "bench_timing.py",
    "bench_clouds.py",
    "bench_policy.py",
    "bench_eval.py",
    "bench_finetune.py",
    "bench_real.py",
    "bench_faults.py",
    "bench_distributed.py",
    "bench_batch_invariance.py",
]


def main() -> None:
    for name in BENCHMARKS:
        print(f"== {name}", flush=True)
        subprocess.run([sys.executable, str(HERE / name)], check=True)


if __name__ == "__main__":
    main()
