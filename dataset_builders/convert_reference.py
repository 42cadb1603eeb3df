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

Before anything is written, every input is checked: a file, HDF5, the obstacle arrays of one K (cuboids) and one M
(cylinders) of the widths above, `global_solutions_lengths` of shape (N,) holding whole numbers 2..T, N > 0, no
negative size, every value finite, every state inside the joint limits, unit quaternions, and no joint moving more
than `--max-joint-step` rad between consecutive states (default `MAX_JOINT_STEP_RAD`, about twice the fastest
joint's velocity limit over one 0.055 s step: a larger jump is a broken or resampled file, not a trajectory).
The first offending file, key and row is named. Reading needs h5py: `pip install
"lerobot_policy_avoid_everything[convert]"`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from lerobot_avoid_everything._cli import USER_ERRORS, ArgumentParser, error_text, flag_names, push_failed
from lerobot_avoid_everything._resources import (
    check_distinct,
    check_hub_reachable,
    check_output_apart,
    check_repo_id,
    resolve_path,
)
from lerobot_avoid_everything.data.writer import SPLITS, Episode, check_root, root_lock, write_dataset
from lerobot_avoid_everything.scenes.families import FAMILIES
from lerobot_avoid_everything.task import DEFAULT_FPS

MAX_JOINT_STEP_RAD = 0.3
# Each obstacle key's last dimension, and which count (K cuboids, M cylinders) its middle one is.
OBSTACLE_WIDTH = {
    "cuboid_centers": ("K", 3),
    "cuboid_dims": ("K", 3),
    "cuboid_quaternions": ("K", 4),
    "cylinder_centers": ("M", 3),
    "cylinder_radii": ("M", 1),
    "cylinder_heights": ("M", 1),
    "cylinder_quaternions": ("M", 4),
}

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


def _check_shapes(path: Path, key: str, shapes: dict[str, tuple[int, ...]]) -> None:
    """The solutions (N, T, 7) with N > 0, and each obstacle key (N, K or M, width) with one K and one M."""
    sol = shapes[key]
    if len(sol) != 3 or sol[2] != 7:
        raise ValueError(f"{path}: '{key}' must have shape (N, T, 7), got {sol}")
    if sol[0] == 0:
        raise ValueError(f"{path}: '{key}' holds no trajectory (N = 0)")
    counts: dict[str, tuple[str, int]] = {}
    for k, (count, width) in OBSTACLE_WIDTH.items():
        shape = shapes[k]
        if len(shape) != 3 or shape[2] != width:
            raise ValueError(f"{path}: '{k}' must have shape (N, {count}, {width}), got {shape}")
        if shape[0] != sol[0]:
            raise ValueError(f"{path}: '{k}' has {shape[0]} rows but '{key}' has {sol[0]}")
        first = counts.setdefault(count, (k, shape[1]))
        if shape[1] != first[1]:
            raise ValueError(f"{path}: '{k}' has {count} = {shape[1]} but '{first[0]}' has {first[1]}")


def _lengths(path: Path, raw: np.ndarray, n: int, horizon: int) -> np.ndarray:
    """`global_solutions_lengths` as whole numbers of shape (N,), each 2..T."""
    raw = np.asarray(raw)
    if raw.shape not in ((n,), (n, 1)):
        raise ValueError(f"{path}: 'global_solutions_lengths' must have shape ({n},), got {raw.shape}")
    raw = raw.reshape(-1)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{path}: 'global_solutions_lengths' must hold whole numbers, got dtype {raw.dtype}")
    with np.errstate(invalid="ignore"):
        fractional = ~np.isfinite(raw) | (raw != np.round(raw)) if raw.dtype.kind == "f" else np.zeros(n, bool)
    if fractional.any():
        row = int(np.flatnonzero(fractional)[0])
        raise ValueError(f"{path}: 'global_solutions_lengths' row {row} is {raw[row]}, not a whole number")
    lengths = raw.astype(np.int64)
    bad = (lengths < 2) | (lengths > horizon)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{path}: trajectory {row} has length {lengths[row]}; a trajectory needs 2 to {horizon} states"
        )
    return lengths


def _validate(
    path: Path,
    key: str,
    sols: np.ndarray,
    lengths: np.ndarray,
    obs: dict[str, np.ndarray],
    max_joint_step: float = MAX_JOINT_STEP_RAD,
) -> None:
    """Every array finite, every used state inside the joint limits, no joint jump above `max_joint_step`, no
    negative size, every real obstacle's quaternion of unit norm; the first offending row is named with its file
    and key."""
    from lerobot_avoid_everything.robot import constants as C

    used = np.arange(sols.shape[1])[None, :] < lengths[:, None]
    checks = [(key, ~np.isfinite(sols) & used[..., None], "is not finite")]
    outside = ((sols < C.JOINT_LIMITS_LOWER - 1e-6) | (sols > C.JOINT_LIMITS_UPPER + 1e-6)) & used[..., None]
    checks.append((key, outside, "leaves the joint limits"))
    with np.errstate(invalid="ignore"):
        jump = np.abs(np.diff(sols, axis=1)).max(-1, initial=0.0) > max_joint_step
    checks.append(
        (key, jump & used[:, 1:], f"moves a joint more than --max-joint-step {max_joint_step} rad in one step")
    )
    checks += [(k, ~np.isfinite(v), "is not finite") for k, v in obs.items()]
    checks += [(k, obs[k] < 0, "has a negative size") for k in ("cuboid_dims", "cylinder_radii", "cylinder_heights")]
    for kind, size_keys in (("cuboid", ("cuboid_dims",)), ("cylinder", ("cylinder_radii", "cylinder_heights"))):
        real = np.all([(obs[k] > 0).all(-1) for k in size_keys], axis=0)
        norm = np.linalg.norm(obs[f"{kind}_quaternions"], axis=-1)
        checks.append((f"{kind}_quaternions", real & (np.abs(norm - 1) > 1e-3), "is not a unit quaternion"))
    for name, bad, what in checks:
        row = _first_bad(bad)
        if row is not None:
            raise ValueError(f"{path}: '{name}' row {row} {what}; nothing was written")


def read_reference(path: Path, task: str, split: str, max_joint_step: float = MAX_JOINT_STEP_RAD) -> list[Episode]:
    try:
        import h5py
    except ImportError:
        raise ImportError(
            'reading reference data needs h5py: pip install "lerobot_policy_avoid_everything[convert]"'
        ) from None

    from lerobot_avoid_everything.geometry.transforms import matrix_to_pose
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise ValueError(f"{path}: not an HDF5 file")
    with h5py.File(path, "r") as f:
        layout, key = detect_layout(f)
        missing = [k for k in OBSTACLE_KEYS if k not in f]
        if missing:
            raise KeyError(f"{path}: {layout} layout but missing obstacle key(s) {missing}")
        for k in (key, *OBSTACLE_KEYS, *(("global_solutions_lengths",) if layout == "avoid_everything" else ())):
            if not isinstance(f[k], h5py.Dataset):
                raise ValueError(f"{path}: '{k}' is an HDF5 {type(f[k]).__name__.lower()}, not an array")
        _check_shapes(path, key, {k: f[k].shape for k in (key, *OBSTACLE_KEYS)})
        sols = np.asarray(f[key], dtype=np.float64)
        lengths = (
            _lengths(path, f["global_solutions_lengths"][()], len(sols), sols.shape[1])
            if layout == "avoid_everything"
            else np.array([_trimmed_length(s) for s in sols])
        )
        obs = {k: np.asarray(f[k], dtype=np.float32) for k in OBSTACLE_KEYS}
    if layout != "avoid_everything":
        lengths = _lengths(path, lengths, len(sols), sols.shape[1])
    _validate(path, key, sols, lengths, obs, max_joint_step)
    last = np.stack([s[length - 1] for s, length in zip(sols, lengths, strict=True)])
    targets = matrix_to_pose(frame_pose(torch.as_tensor(last))).numpy().astype(np.float32)
    cub = np.concatenate([obs["cuboid_centers"], obs["cuboid_quaternions"], obs["cuboid_dims"]], axis=-1)
    cyl = np.concatenate(
        [obs["cylinder_centers"], obs["cylinder_quaternions"], obs["cylinder_radii"], obs["cylinder_heights"]], axis=-1
    )
    # Zero-size rows are padding: make them all-zero rows, as the contract pads.
    cub[(obs["cuboid_dims"] <= 0).any(-1)] = 0.0
    cyl[((obs["cylinder_radii"] <= 0) | (obs["cylinder_heights"] <= 0))[..., 0]] = 0.0
    return [
        Episode(sols[i, : lengths[i]], targets[i], cub[i], cyl[i], task, split, scene_index=i) for i in range(len(sols))
    ]


def main(argv: list[str] | None = None) -> None:
    p = ArgumentParser(prog="python -m dataset_builders.convert_reference", description=__doc__.split("\n\n")[0])
    p.add_argument("hdf5", nargs="+", help="reference .hdf5 file(s)")
    p.add_argument("--root", required=True)
    p.add_argument("--repo-id", default="local/avoid_everything_reference")
    p.add_argument("--family", choices=tuple(FAMILIES), default="cubby", help="scene family, used in the `task` string")
    p.add_argument("--split", choices=SPLITS, default="train")
    p.add_argument("--fps", type=int, default=DEFAULT_FPS, help="the reference's timestep is 0.055 s")
    p.add_argument(
        "--max-joint-step",
        type=float,
        default=MAX_JOINT_STEP_RAD,
        help="largest joint change between consecutive states, rad; a larger one refuses the file",
    )
    p.add_argument("--overwrite", action="store_true", help="replace whatever --root holds")
    p.add_argument("--push-to-hub", action="store_true")
    args = p.parse_args(argv)
    if args.fps < 1:
        p.error(f"--fps must be >= 1, got {args.fps}")
    if not 0 < args.max_joint_step < np.inf:
        p.error(f"--max-joint-step must be a positive finite number of rad, got {args.max_joint_step}")
    try:  # paths resolved (symlinks too) before the lock and any check that decides with them
        inputs = [resolve_path(h, "hdf5") for h in args.hdf5]
        check_distinct(inputs, "hdf5")
        root = resolve_path(args.root, "root")
        check_output_apart(root, inputs, "root", "hdf5")
        check_repo_id(args.repo_id, "repo_id")
        if args.push_to_hub:
            check_hub_reachable(args.repo_id, "push_to_hub")
    except USER_ERRORS as exc:
        p.error(flag_names(error_text(exc), p))
    params = {"sources": [str(h) for h in inputs], "family": args.family, "split": args.split}
    # The root first, then every input read and validated, all under the root's lock: nothing is written until
    # all of it is good, and no other writer changes the root in between.
    try:
        with root_lock(root, "convert_reference"):
            check_root(root, params, args.overwrite)
            episodes = [
                ep
                for path in inputs
                for ep in read_reference(path, f"{args.family}/reference", args.split, args.max_joint_step)
            ]
            k = max(len(e.cuboids) for e in episodes)
            m = max(len(e.cylinders) for e in episodes)
            write_dataset(root, args.repo_id, episodes, args.fps, k, m, params=params, overwrite=args.overwrite)
    except (*USER_ERRORS, ImportError, OSError) as exc:
        p.error(flag_names(error_text(exc), p))
    print(f"{len(episodes)} episodes written to {root}")
    if args.push_to_hub:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        try:
            LeRobotDataset(args.repo_id, root=root).push_to_hub(tags=["avoid-everything", "franka-panda"])
        except Exception as exc:  # the network or the Hub failing now: the dataset is written and kept
            push_failed(p.prog, root, args.repo_id, exc)


if __name__ == "__main__":
    main()
