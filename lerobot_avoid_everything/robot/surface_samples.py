"""Generate the fixed robot surface samples shipped in `assets/robot_points.npz` (run once; reproducible).

`python -m lerobot_avoid_everything.robot.surface_samples` rewrites the file. Three sets, each point stored in
the frame of the link it lies on, with that link's id (index into `constants.GEOMETRY_LINKS`):
- `robot`: 2,048 points on every link (the Mπformer's robot input, FACTS §2),
- `loss`: 1,024 points without link0 (the BC and collision losses, FACTS §4),
- `gripper`: 128 points on the open hand and fingers, expressed in the `right_gripper` frame (target points).
Points are allotted to links in proportion to mesh area (largest remainder), then spread evenly within each
link by farthest point sampling over a dense area-weighted sample, so every run gives the same points.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_avoid_everything.robot.constants import GEOMETRY_LINKS
from lerobot_avoid_everything.robot.description import ASSETS_DIR, URDF_PATH

POINTS_PATH = ASSETS_DIR / "robot_points.npz"
COUNTS = {"robot": 2048, "loss": 1024, "gripper": 128}
_LINK_SETS = {
    "robot": GEOMETRY_LINKS,
    "loss": GEOMETRY_LINKS[1:],
    "gripper": ("panda_hand", "panda_leftfinger", "panda_rightfinger"),
}
_DENSE_FACTOR = 24


def allot(areas: np.ndarray, total: int) -> np.ndarray:
    """Integer counts proportional to `areas` that sum to `total` (largest remainder, ties by order)."""
    exact = areas / areas.sum() * total
    counts = np.floor(exact).astype(int)
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[: total - counts.sum()]] += 1
    return counts


def even_sample(mesh, count: int, seed: int) -> np.ndarray:
    """`count` well-spread surface points of `mesh`: FPS over a dense seeded area-weighted sample."""
    import fpsample

    from lerobot_avoid_everything.robot.urdf_meshes import sample_surface

    dense, _ = sample_surface(mesh, max(count * _DENSE_FACTOR, 256), seed)
    idx = fpsample.fps_sampling(dense, count, start_idx=0)
    return dense[np.sort(idx)]


def generate(seed: int = 0) -> dict[str, np.ndarray]:
    import torch

    from lerobot_avoid_everything.robot.constants import NEUTRAL_CONFIG
    from lerobot_avoid_everything.robot.kinematics import forward_kinematics
    from lerobot_avoid_everything.robot.urdf_meshes import collision_meshes

    meshes = collision_meshes(URDF_PATH)
    out: dict[str, np.ndarray] = {}
    for set_name, links in _LINK_SETS.items():
        counts = allot(np.array([meshes[name].area for name in links]), COUNTS[set_name])
        points, link_ids = [], []
        for k, (name, count) in enumerate(zip(links, counts, strict=True)):
            points.append(even_sample(meshes[name], int(count), seed + 1000 * k + len(set_name)))
            link_ids.append(np.full(count, GEOMETRY_LINKS.index(name)))
        out[f"{set_name}_points"] = np.concatenate(points).astype(np.float32)
        out[f"{set_name}_link_ids"] = np.concatenate(link_ids).astype(np.int64)
    # Target points live in the right_gripper frame: move them there once, here, with the description's FK.
    q = torch.as_tensor(NEUTRAL_CONFIG, dtype=torch.float64)[None]
    T_hand, T_lf, T_rf, T_rg = forward_kinematics(
        q, ("panda_hand", "panda_leftfinger", "panda_rightfinger", "right_gripper")
    )[0].numpy()
    T_rg_inv = np.linalg.inv(T_rg)
    by_link = {GEOMETRY_LINKS.index("panda_hand"): T_hand, GEOMETRY_LINKS.index("panda_leftfinger"): T_lf}
    by_link[GEOMETRY_LINKS.index("panda_rightfinger")] = T_rf
    g = out["gripper_points"].astype(np.float64)
    for lid, T in by_link.items():
        mask = out["gripper_link_ids"] == lid
        rel = T_rg_inv @ T
        g[mask] = g[mask] @ rel[:3, :3].T + rel[:3, 3]
    out["gripper_points"] = g.astype(np.float32)
    return out


def main(argv: list[str] | None = None) -> None:
    from lerobot_avoid_everything._cli import ArgumentParser

    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=POINTS_PATH)
    args = parser.parse_args(argv)
    if args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    data = generate(args.seed)
    np.savez_compressed(args.out, **data)
    for set_name in COUNTS:
        ids, counts = np.unique(data[f"{set_name}_link_ids"], return_counts=True)
        per_link = ", ".join(
            f"{GEOMETRY_LINKS[i].removeprefix('panda_')} {c}" for i, c in zip(ids, counts, strict=True)
        )
        print(f"{set_name}: {len(data[f'{set_name}_points'])} points ({per_link})")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
