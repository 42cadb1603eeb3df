"""Write expert trajectories as a LeRobotDataset v3 with exactly the features of the data contract.

One episode per trajectory; frame t holds the state at t and, as the action, the state at t + 1 (the last
frame's action repeats its state: "stay"). Episodes are written split by split (train, val, test), so each
split is a contiguous episode range, recorded in `meta/info.json` under `splits` as LeRobot expects.

Nothing the writer did not write is ever deleted: a dataset is written into `<root>.partial` and moved to `root`
when complete, and an existing `root` is replaced only when it is empty, when it holds this writer's marker
(`meta/avoid_everything_writer.json`) with the same parameters, or with `overwrite=True`.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_avoid_everything.contract import OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
from lerobot_avoid_everything.geometry.scene import CUBOID_DIM, CYLINDER_DIM
from lerobot_avoid_everything.robot.constants import JOINT_NAMES

SPLITS = ("train", "val", "test")
ROBOT_TYPE = "franka_panda"
MARKER = "avoid_everything_writer.json"  # in meta/: this writer made the dataset, from these parameters


@dataclass
class Episode:
    trajectory: np.ndarray  # (T, 7) rad
    target: np.ndarray  # (7,) xyz + wxyz
    cuboids: np.ndarray  # (K', 10) rows of this scene (padded later)
    cylinders: np.ndarray  # (M', 9)
    task: str  # "<family>/<problem type>"
    split: str = "train"
    scene_index: int = -1
    # (7,) rad, the goal configuration of the problem (`task.choose_goal`); None: the trajectory's last state,
    # where the expert ended (converted reference data, whose rule is unknown).
    goal: np.ndarray | None = None


def features(max_cuboids: int, max_cylinders: int) -> dict:
    joints = list(JOINT_NAMES)
    return {
        OBS_STATE: {"dtype": "float32", "shape": (7,), "names": joints},
        OBS_TARGET: {"dtype": "float32", "shape": (7,), "names": ["x", "y", "z", "qw", "qx", "qy", "qz"]},
        OBS_GOAL: {"dtype": "float32", "shape": (7,), "names": joints},
        OBS_SCENE_CUBOIDS: {"dtype": "float32", "shape": (max_cuboids, CUBOID_DIM), "names": None},
        OBS_SCENE_CYLINDERS: {"dtype": "float32", "shape": (max_cylinders, CYLINDER_DIM), "names": None},
        ACTION: {"dtype": "float32", "shape": (7,), "names": joints},
    }


def _pad(rows: np.ndarray, n: int, width: int, name: str) -> np.ndarray:
    rows = np.asarray(rows, dtype=np.float32).reshape(-1, width)
    if len(rows) > n:
        raise ValueError(f"a scene has {len(rows)} {name} rows but the dataset holds {n}; raise --max-{name}")
    out = np.zeros((n, width), dtype=np.float32)
    out[: len(rows)] = rows
    return out


def check_root(root: Path, params: dict | None = None, overwrite: bool = False) -> None:
    """Refuse, before any work is done, a `root` the writer may not write: not a directory, not writable, or
    holding anything but this writer's dataset of the same `params` (unless `overwrite`)."""
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise NotADirectoryError(f"dataset root {root} is a file, not a folder")
    existing = next(p for p in (root, *root.absolute().parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(f"dataset root {root}: {existing} is not writable")
    if overwrite or not root.exists() or not any(root.iterdir()):
        return
    marker = root / "meta" / MARKER
    if not marker.is_file():
        raise FileExistsError(
            f"dataset root {root} is not empty and is not a dataset this builder wrote (no meta/{MARKER});"
            " nothing was changed: choose a new or empty folder, or pass --overwrite to replace it"
        )
    written = json.loads(marker.read_text()).get("params")
    if params is not None and written != _as_stored(params):
        raise FileExistsError(
            f"dataset root {root} holds a dataset of other parameters ({marker}); nothing was changed:"
            " choose another folder, or pass --overwrite to replace it"
        )


def _as_stored(params: dict) -> dict:
    return json.loads(json.dumps(params, default=str))  # tuples as lists, as the marker holds them


def write_dataset(
    root: Path,
    repo_id: str,
    episodes: list[Episode],
    fps: int,
    max_cuboids: int,
    max_cylinders: int,
    progress: bool = True,
    params: dict | None = None,
    overwrite: bool = False,
) -> tuple[list[Episode], dict[str, str]]:
    """Write the dataset at `root` (see `check_root` for when an existing one is replaced); returns
    (episodes in written order, splits)."""
    import datasets
    from lerobot.datasets.io_utils import write_info
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    root = Path(root).absolute()  # `--root .` has no name to put a `.partial` sibling beside
    check_root(root, params, overwrite)
    partial = root.with_name(f"{root.name}.partial")  # ours by name: an interrupted write of this root
    if partial.exists():
        shutil.rmtree(partial)
    datasets.disable_progress_bars()  # one "Map" bar per saved episode otherwise; ours counts episodes
    ds = LeRobotDataset.create(
        repo_id,
        fps=fps,
        features=features(max_cuboids, max_cylinders),
        root=partial,
        robot_type=ROBOT_TYPE,
        use_videos=False,
    )
    marker = {"writer": "lerobot_avoid_everything", "params": None if params is None else _as_stored(params)}
    (partial / "meta" / MARKER).write_text(json.dumps(marker, indent=2))
    ordered = [e for split in SPLITS for e in episodes if e.split == split]
    for ep in tqdm(ordered, desc="writing episodes", disable=not progress, unit="ep"):
        cub = _pad(ep.cuboids, max_cuboids, CUBOID_DIM, "cuboids")
        cyl = _pad(ep.cylinders, max_cylinders, CYLINDER_DIM, "cylinders")
        traj = np.asarray(ep.trajectory, dtype=np.float32)
        target = np.asarray(ep.target, dtype=np.float32)
        goal = traj[-1] if ep.goal is None else np.asarray(ep.goal, dtype=np.float32)
        for t in range(len(traj)):
            ds.add_frame(
                {
                    OBS_STATE: traj[t],
                    OBS_TARGET: target,
                    OBS_GOAL: goal,
                    OBS_SCENE_CUBOIDS: cub,
                    OBS_SCENE_CYLINDERS: cyl,
                    ACTION: traj[min(t + 1, len(traj) - 1)],
                    "task": ep.task,
                }
            )
        ds.save_episode()
    ds.finalize()
    splits, start = {}, 0
    for split in SPLITS:
        n = sum(1 for e in ordered if e.split == split)
        if n:
            splits[split] = f"{start}:{start + n}"
        start += n
    ds.meta.info.splits = splits
    write_info(ds.meta.info, ds.root)
    if root.exists():  # checked above: empty, ours with the same parameters, or overwrite was asked for
        shutil.rmtree(root)
    os.replace(partial, root)
    return ordered, splits
