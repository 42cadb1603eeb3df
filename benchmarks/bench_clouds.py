"""Obstacle clouds at training against those at evaluation: what share is floor, what share is out of reach.

Training clouds: the policy's sampler on the scene primitives (`sample_scene_surface`, 4,096 points). Depth
clouds: the env's randomised depth camera on the same kind of scenes (`obs_type="depth"`, 4,096 points).
Run: `python benchmarks/bench_clouds.py --scenes 12`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._results import machine, write_section  # noqa: E402

FLOOR_Z = 5e-3  # m: points this close to z = 0 count as floor (depth noise included)
REACH = 1.2  # m from the base: beyond the Panda's reach


def shares(points: np.ndarray) -> tuple[float, float, float]:
    return (
        float((np.abs(points[:, 2]) < FLOOR_Z).mean()),
        float((points[:, 2] < -FLOOR_Z).mean()),
        float((np.linalg.norm(points, axis=1) > REACH).mean()),
    )


def main() -> None:
    from lerobot_avoid_everything.geometry.sampling import sample_scene_surface
    from lerobot_avoid_everything.sim.env import AvoidEverythingEnv

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=12)
    args = ap.parse_args()
    rows = ["| family | cloud | floor share | below the floor's top | beyond 1.2 m |", "|---|---|---|---|---|"]
    for family in ("tabletop", "cubby", "merged_cubby", "dresser"):
        train, depth, seed = [], [], -1
        while len(train) < args.scenes:
            seed += 1
            env = AvoidEverythingEnv(task=family, obs_type="depth", render_mode=None)
            try:
                obs, _ = env.reset(seed=seed)
            except RuntimeError:  # the family's sampler found no solvable problem for this seed
                continue
            p = env.unwrapped.problem if hasattr(env, "unwrapped") else env.problem
            depth.append(shares(obs["environment_state"]))
            cloud = sample_scene_surface(
                torch.as_tensor(p.cuboids)[None].float(),
                torch.as_tensor(p.cylinders)[None].float(),
                4096,
                torch.Generator().manual_seed(seed),
            )[0].numpy()
            train.append(shares(cloud))
            env.close()
        for name, values in (("training (primitives)", train), ("evaluation (depth camera)", depth)):
            m = np.mean(values, axis=0)
            rows.append(f"| {family} | {name} | {100 * m[0]:.0f} % | {100 * m[1]:.1f} % | {100 * m[2]:.0f} % |")
    table = "\n".join(rows)
    print(table)
    write_section(
        "clouds",
        f"""## Obstacle clouds: training against evaluation

Machine: {machine()}. Command: `python benchmarks/bench_clouds.py --scenes {args.scenes}`. Same scenes, 4,096
points each. The floor is the reference's 2 × 2 × 0.0045 m slab; faces that face down at or below the ground
(the floor's underside, the bottoms of boxes standing on it) get no training points, as no camera sees them.

{table}
""",
    )


if __name__ == "__main__":
    main()
