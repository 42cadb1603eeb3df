"""Obstacle clouds at training against those at evaluation, and the camera model against the rendered camera.

Training clouds: the policy's sampler on the scene primitives (`sample_scene_surface`, 4,096 points), and the
camera model a `camera_cloud_share` of them is drawn from (`geometry.camera.sample_camera_view`). Depth clouds: the
env's randomised depth camera on the same scenes (`obs_type="depth"`, 4,096 points); the camera model is given the
same camera pose. Run: `python benchmarks/bench_clouds.py --scenes 12`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._results import machine, write_section  # noqa: E402

FLOOR_Z = 5e-3  # m: points this close to z = 0 count as floor (depth noise included)
REACH = 1.2  # m from the base: beyond the Panda's reach
ON_SURFACE_M = 0.01  # a cloud point this near a rendered obstacle pixel's point lies where the camera saw one
COVER_M = 0.02  # a surface point this near a cloud point is covered by it (FACTS: a cubby's ~18 % at 2 cm)
NUM_POINTS = 4096


def shares(points: np.ndarray) -> tuple[float, float, float]:
    return (
        float((np.abs(points[:, 2]) < FLOOR_Z).mean()),
        float((points[:, 2] < -FLOOR_Z).mean()),
        float((np.linalg.norm(points, axis=1) > REACH).mean()),
    )


def compare(seed: int, family: str) -> dict | None:
    """One scene of `family` through the rendered camera and through the model at the same pose."""
    from scipy.spatial import cKDTree

    from lerobot_avoid_everything.geometry.camera import sample_camera_view
    from lerobot_avoid_everything.geometry.sampling import sample_scene_surface
    from lerobot_avoid_everything.sim.env import AvoidEverythingEnv
    from lerobot_avoid_everything.sim.model import DEPTH_CAMERA

    env = AvoidEverythingEnv(task=family, obs_type="depth", render_mode=None)
    try:
        obs, _ = env.reset(seed=seed)
    except RuntimeError:  # the family's sampler found no solvable problem for this seed
        return None
    e = env.unwrapped
    depth = obs["environment_state"]
    pixels = e._camera.points(e.data)  # every obstacle pixel of the frame the env's cloud was drawn from
    cam = e.model.camera(DEPTH_CAMERA).id
    pos = torch.as_tensor(e.data.cam_xpos[cam])[None]
    R = torch.as_tensor(e.data.cam_xmat[cam].reshape(3, 3))[None]
    cub = torch.as_tensor(e.problem.cuboids)[None].float()
    cyl = torch.as_tensor(e.problem.cylinders)[None].float()
    env.close()
    g = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    view = sample_camera_view(cub, cyl, NUM_POINTS, pos.float(), R.float(), g)[0].numpy()
    ms = 1e3 * (time.perf_counter() - t0)
    whole = sample_scene_surface(cub, cyl, NUM_POINTS, g)[0].numpy()
    dense = sample_scene_surface(cub, cyl, 40_000, torch.Generator().manual_seed(10_000 + seed))[0].numpy()
    seen = cKDTree(pixels)

    def covered(cloud: np.ndarray) -> float:
        return float((cKDTree(cloud).query(dense)[0] < COVER_M).mean())

    return {
        "shares": {"whole": shares(whole), "view": shares(view), "depth": shares(depth)},
        "on_seen": {k: float((seen.query(c)[0] < ON_SURFACE_M).mean()) for k, c in (("view", view), ("whole", whole))},
        "depth_near_view": float((cKDTree(view).query(depth)[0] < COVER_M).mean()),
        "coverage": {"depth": covered(depth), "view": covered(view), "whole": covered(whole)},
        "ms": ms,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=12)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = ["| family | cloud | floor share | below the floor's top | beyond 1.2 m |", "|---|---|---|---|---|"]
    agree = [
        "| family | scenes | view points on a rendered surface | whole-surface points on one | depth points near the view |"
        " surface covered: depth camera | camera model | whole surface | ms per view |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    names = {"whole": "training (primitives)", "view": "training (camera model)", "depth": "evaluation (depth camera)"}
    for family in ("tabletop", "cubby", "merged_cubby", "dresser"):
        found, seed = [], -1
        while len(found) < args.scenes:
            seed += 1
            r = compare(seed, family)
            if r is not None:
                found.append(r)
        for key, name in names.items():
            m = np.mean([r["shares"][key] for r in found], axis=0)
            rows.append(f"| {family} | {name} | {100 * m[0]:.0f} % | {100 * m[1]:.1f} % | {100 * m[2]:.0f} % |")

        def pct(values: list[float]) -> str:
            return f"{100 * np.mean(values):.1f} %"

        cover = [pct([r["coverage"][k] for r in found]) for k in ("depth", "view", "whole")]
        agree.append(
            f"| {family} | {len(found)} | {pct([r['on_seen']['view'] for r in found])} |"
            f" {pct([r['on_seen']['whole'] for r in found])} | {pct([r['depth_near_view'] for r in found])} |"
            f" {' | '.join(cover)} | {np.median([r['ms'] for r in found[1:]]):.0f} |"
        )
    table, agreement = "\n".join(rows), "\n".join(agree)
    print(table + "\n\n" + agreement)
    write_section(
        "clouds",
        f"""## Obstacle clouds: training against evaluation, and the camera model against the rendered camera

Machine: {machine()}. Command: `python benchmarks/bench_clouds.py --scenes {args.scenes}`. Same scenes, {NUM_POINTS:,}
points each. The floor is the reference's 2 × 2 × 0.0045 m slab; faces that face down at or below the ground
(the floor's underside, the bottoms of boxes standing on it) get no whole-surface points, as no camera sees them.
The camera model (`geometry.camera.sample_camera_view`, what `--policy.camera_cloud_share` trains on) is given
the pose of the env's randomised camera for the same scene.

{table}

The camera model against the rendered frame (640 × 480, MuJoCo, the same pose): the share of its points within
{ON_SURFACE_M * 100:.0f} cm of a rendered obstacle pixel (every pixel, not the 4,096 of the env's cloud), the same for the
whole-surface sample (the training clouds without the model), the share of the env's depth cloud within
{COVER_M * 100:.0f} cm of a model point, and the share of each scene's surface (40,000 uniform samples) within {COVER_M * 100:.0f} cm
of each cloud. ms per view: one scene, {NUM_POINTS:,} points, one thread, the median.

{agreement}
""",
    )


if __name__ == "__main__":
    main()
