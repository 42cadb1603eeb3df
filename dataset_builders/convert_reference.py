"""Convert the reference HDF5 datasets into LeRobotDataset v3: `python -m dataset_builders.convert_reference --help`.

Two layouts are read (shared/reference/FACTS.md §5):
- Avoid Everything: `global_solutions (N, 60, 7)` edge-padded with `global_solutions_lengths (N,)`;
- MπNets: `hybrid_solutions` or `global_solutions` of `(N, 50, 7)`, edge-padded, no lengths (the padding is
  found as the trailing repeats of the last state).
Both carry the obstacles as `cuboid_centers (N, K, 3)`, `cuboid_dims (N, K, 3)`, `cuboid_quaternions (N, K, 4)`
(wxyz), `cylinder_centers (N, M, 3)`, `cylinder_radii (N, M, 1)`, `cylinder_heights (N, M, 1)`,
`cylinder_quaternions (N, M, 4)`; zero-size rows are padding. The target is the `right_gripper` pose reached at
the end of each trajectory, and the goal configuration (`observation.goal`) the configuration it ends at: the
reference's expert planned to any IK solution, so where it ended is the only goal its data agrees with. Every
trajectory is one episode, all in the split given by `--split`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from lerobot_avoid_everything.data.writer import SPLITS, Episode, check_root, write_dataset
from lerobot_avoid_everything.task import DEFAULT_FPS

OBSTACLE_KEYS = (
    "cuboid_centers",
    "cuboid_dims",
    "cuboid_quaternions",
    "cylinder_centers",
    "cylinder_radii",
    "cylinder_heights",
    "cylinder_quaternions",
)


def detect_layout(f) -> tuple[str, str]:
    """(layout, solutions key); raises KeyError naming what is missing."""
    if "global_solutions" in f and "global_solutions_lengths" in f:
        return "avoid_everything", "global_solutions"
    if "hybrid_solutions" in f:
        return "mpinets", "hybrid_solutions"
    if "global_solutions" in f:
        return "mpinets", "global_solutions"
    raise KeyError(
        "not a reference file: missing 'global_solutions' (with 'global_solutions_lengths' for Avoid Everything)"
        f" or 'hybrid_solutions' (MπNets); keys present: {sorted(f.keys())}"
    )


def _trimmed_length(traj: np.ndarray) -> int:
    n = len(traj)
    while n > 1 and np.array_equal(traj[n - 1], traj[n - 2]):
        n -= 1
    return n


def _first_bad(mask: np.ndarray) -> int | None:
    rows = np.flatnonzero(mask.reshape(len(mask), -1).any(axis=1))
    return int(rows[0]) if len(rows) else None


def _validate(path: Path, key: str, sols: np.ndarray, lengths: np.ndarray, obs: dict[str, np.ndarray]) -> None:
    """Every array finite, every used state inside the joint limits, every real obstacle's quaternion of unit
    norm; the first offending row is named with its file and key."""
    from lerobot_avoid_everything.robot import constants as C

    used = np.arange(sols.shape[1])[None, :] < lengths[:, None]
    checks = [(key, ~np.isfinite(sols) & used[..., None], "is not finite")]
    outside = ((sols < C.JOINT_LIMITS_LOWER - 1e-6) | (sols > C.JOINT_LIMITS_UPPER + 1e-6)) & used[..., None]
    checks.append((key, outside, "leaves the joint limits"))
    checks += [(k, ~np.isfinite(v), "is not finite") for k, v in obs.items()]
    for kind, size_keys in (("cuboid", ("cuboid_dims",)), ("cylinder", ("cylinder_radii", "cylinder_heights"))):
        real = np.all([(obs[k] > 0).all(-1) for k in size_keys], axis=0)
        norm = np.linalg.norm(obs[f"{kind}_quaternions"], axis=-1)
        checks.append((f"{kind}_quaternions", real & (np.abs(norm - 1) > 1e-3), "is not a unit quaternion"))
    for name, bad, what in checks:
        row = _first_bad(bad)
        if row is not None:
            raise ValueError(f"{path}: '{name}' row {row} {what}; nothing was written")


def read_reference(path: Path, task: str, split: str) -> list[Episode]:
    import h5py

    from lerobot_avoid_everything.geometry.transforms import matrix_to_pose
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    with h5py.File(path, "r") as f:
        layout, key = detect_layout(f)
        missing = [k for k in OBSTACLE_KEYS if k not in f]
        if missing:
            raise KeyError(f"{path}: {layout} layout but missing obstacle key(s) {missing}")
        sols = np.asarray(f[key], dtype=np.float64)
        if sols.ndim != 3 or sols.shape[2] != 7:
            raise ValueError(f"{path}: '{key}' must have shape (N, T, 7), got {sols.shape}")
        n = len(sols)
        for k in OBSTACLE_KEYS:
            if f[k].shape[0] != n:
                raise ValueError(f"{path}: '{k}' has {f[k].shape[0]} rows but '{key}' has {n}")
        lengths = (
            np.asarray(f["global_solutions_lengths"], dtype=np.int64).reshape(-1)
            if layout == "avoid_everything"
            else np.array([_trimmed_length(s) for s in sols])
        )
        obs = {k: np.asarray(f[k], dtype=np.float32) for k in OBSTACLE_KEYS}
    if ((lengths < 2) | (lengths > sols.shape[1])).any():
        row = int(np.flatnonzero((lengths < 2) | (lengths > sols.shape[1]))[0])
        raise ValueError(
            f"{path}: trajectory {row} has length {lengths[row]}; a trajectory needs 2 to {sols.shape[1]} states"
        )
    _validate(path, key, sols, lengths, obs)
    last = np.stack([s[length - 1] for s, length in zip(sols, lengths, strict=True)])
    targets = matrix_to_pose(frame_pose(torch.as_tensor(last))).numpy().astype(np.float32)
    cub = np.concatenate([obs["cuboid_centers"], obs["cuboid_quaternions"], obs["cuboid_dims"]], axis=-1)
    cyl = np.concatenate(
        [obs["cylinder_centers"], obs["cylinder_quaternions"], obs["cylinder_radii"], obs["cylinder_heights"]], axis=-1
    )
    # Zero-size rows are padding: make them all-zero rows, as the contract pads.
    cub[(obs["cuboid_dims"] <= 0).any(-1)] = 0.0
    cyl[((obs["cylinder_radii"] <= 0) | (obs["cylinder_heights"] <= 0))[..., 0]] = 0.0
    return [Episode(sols[i, : lengths[i]], targets[i], cub[i], cyl[i], task, split, scene_index=i) for i in range(n)]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        prog="python -m dataset_builders.convert_reference", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("hdf5", type=Path, nargs="+", help="reference .hdf5 file(s)")
    p.add_argument("--root", type=Path, required=True)
    p.add_argument("--repo-id", default="local/avoid_everything_reference")
    p.add_argument("--family", default="cubby", help="scene family, used in the `task` string")
    p.add_argument("--split", choices=SPLITS, default="train")
    p.add_argument("--fps", type=int, default=DEFAULT_FPS, help="the reference's timestep is 0.055 s")
    p.add_argument("--overwrite", action="store_true", help="replace whatever --root holds")
    p.add_argument("--push-to-hub", action="store_true")
    args = p.parse_args(argv)
    params = {"sources": [str(h.resolve()) for h in args.hdf5], "family": args.family, "split": args.split}
    try:  # the root first, then every input read and validated: nothing is written until all of it is good
        check_root(args.root, params, args.overwrite)
        episodes = [ep for path in args.hdf5 for ep in read_reference(path, f"{args.family}/reference", args.split)]
    except (FileExistsError, NotADirectoryError, PermissionError, KeyError, ValueError, OSError) as exc:
        p.exit(2, f"error: {exc}\n")
    k = max(len(e.cuboids) for e in episodes)
    m = max(len(e.cylinders) for e in episodes)
    write_dataset(args.root, args.repo_id, episodes, args.fps, k, m, params=params, overwrite=args.overwrite)
    print(f"{len(episodes)} episodes written to {args.root}")
    if args.push_to_hub:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        LeRobotDataset(args.repo_id, root=args.root).push_to_hub(tags=["avoid-everything", "franka-panda"])


if __name__ == "__main__":
    main()
