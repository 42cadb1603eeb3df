"""Write expert trajectories as a LeRobotDataset v3 with exactly the features of the data contract.

One episode per trajectory; frame t holds the state at t and, as the action, the state at t + 1 (the last
frame's action repeats its state: "stay"). Episodes are written split by split (train, val, test), so each
split is a contiguous episode range, recorded in `meta/info.json` under `splits` as LeRobot expects.

Nothing the writer did not write is ever deleted:
- a dataset is written into `<root>.partial/dataset` (the `.partial` claimed by an owner file naming `root`; one
  without it is refused and kept) and moved into `root` when complete;
- an existing `root` is written into only when it is empty, when it holds this writer's marker
  (`meta/avoid_everything_writer.json`) with the same parameters, or with `overwrite=True` (which replaces it);
- the marker lists every file the write made (size, mtime): a rerun moves away only those, and only where they
  are unchanged; whatever the user added stays, and a user's file on a path the new write needs is renamed
  `<name>.user-<time>` beside it, with a warning;
- one lock per root (`root_lock`, a flock on `.<root>.lock` beside it) is held by every writer of a root:
  generate for its whole run, the converter, each DAgger round.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import sys
import time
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
PARTIAL_OWNER = "avoid_everything_partial.json"  # in <root>.partial/: whose interrupted write this is
# A marker written before the file table: LeRobot's own layout counts as the writer's.
LEGACY_LAYOUT = ("data", "meta", "README.md")

log = logging.getLogger(__name__)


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
    """Refuse, before any work is done, a `root` the writer may not write: not a directory, not writable, holding
    anything but this writer's dataset of the same `params` (unless `overwrite`), or with a `.partial` beside it
    that another writer made."""
    root = Path(root).absolute()
    if root.exists() and not root.is_dir():
        raise NotADirectoryError(f"dataset root {root} is a file, not a folder")
    existing = next(p for p in (root, *root.parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(f"dataset root {root}: {existing} is not writable")
    _check_partial(root)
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


def _partial_of(root: Path) -> Path:
    return root.with_name(f"{root.name}.partial")


def _check_partial(root: Path) -> None:
    partial = _partial_of(root)
    if not partial.exists():
        return
    owner = partial / PARTIAL_OWNER
    try:
        ours = json.loads(owner.read_text()).get("root") == str(root)
    except (OSError, ValueError, AttributeError):
        ours = False
    if not ours:
        raise FileExistsError(
            f"{partial} exists and is not an interrupted write of {root} (no {PARTIAL_OWNER} naming it);"
            " nothing was changed: move it away or choose another root"
        )


def _as_stored(params: dict) -> dict:
    return json.loads(json.dumps(params, default=str))  # tuples as lists, as the marker holds them


class RootInUseError(RuntimeError):
    """Another process holds the root's lock."""


_HELD: dict[str, int] = {}  # lock path -> depth, so one process may nest the lock (generate around the writer)


@contextlib.contextmanager
def root_lock(root: Path, who: str | None = None):
    """Hold the one lock of `root` for the block: a second writer of the same root (another generate, a converter,
    a DAgger round) is refused at once, naming the holder. The OS releases it when the process dies, so a killed
    run never leaves a stale lock; the empty `.<root>.lock` file stays beside the root."""
    import fcntl

    root = Path(root).absolute()
    path = root.with_name(f".{root.name}.lock")
    key = str(path)
    if _HELD.get(key):
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "pid ?"
            raise RootInUseError(
                f"another run ({holder}) is writing {root}; wait for it to finish or choose another root"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"{who or Path(sys.argv[0]).name or 'python'}, pid {os.getpid()}")
        f.flush()
        _HELD[key] = 1
        try:
            yield
        finally:
            del _HELD[key]
            f.seek(0)
            f.truncate()


def _file_table(folder: Path) -> dict[str, list[int]]:
    table = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            st = path.stat()
            table[path.relative_to(folder).as_posix()] = [st.st_size, st.st_mtime_ns]
    return table


def _owned_files(root: Path) -> dict[str, list[int] | None]:
    """The files of the dataset in `root` that its writer made, with their recorded (size, mtime); None where the
    marker predates the table (then the recorded state is unknown and LeRobot's layout counts as the writer's)."""
    marker = root / "meta" / MARKER
    if not marker.is_file():
        return {}
    table = json.loads(marker.read_text()).get("files")
    if table is not None:
        return {**table, f"meta/{MARKER}": None}
    owned = {}
    for name in LEGACY_LAYOUT:
        top = root / name
        paths = [top] if top.is_file() else sorted(p for p in top.rglob("*") if p.is_file())
        owned.update({p.relative_to(root).as_posix(): None for p in paths})
    return owned


def _install(new: Path, root: Path, trash: Path) -> None:
    """Move the finished dataset `new` into `root`: the old write's unchanged files go to `trash` first, a file of
    the user's on a path the new write needs is renamed aside, and the marker moves last, in one atomic replace."""
    if not root.exists():
        os.replace(new, root)
        return
    _stash_unchanged(root, trash)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    marker = f"meta/{MARKER}"
    names = sorted(_file_table(new))
    for rel in [n for n in names if n != marker] + [marker]:
        dest = root / rel
        if dest.exists() and rel != marker:
            aside = dest.with_name(f"{dest.name}.user-{stamp}")
            os.replace(dest, aside)
            log.warning("%s was changed or added after the last write: kept as %s", dest, aside)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(new / rel, dest)


def _stash_unchanged(root: Path, trash: Path) -> None:
    owned = _owned_files(root)
    for rel, recorded in owned.items():
        path = root / rel
        if not path.is_file():
            continue
        st = path.stat()
        if recorded is not None and [st.st_size, st.st_mtime_ns] != list(recorded):
            continue  # edited since the write: the user's now
        (trash / rel).parent.mkdir(parents=True, exist_ok=True)
        os.replace(path, trash / rel)
    _remove_emptied_folders(root, {Path(rel).parent for rel in owned})


def _remove_emptied_folders(root: Path, folders: set[Path]) -> None:
    """Remove the folders the old write's files lived in where moving them left them empty (deepest first)."""
    every = {p for f in folders for p in (f, *f.parents) if p != Path(".")}
    for rel in sorted(every, key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):  # not empty: something of the user's is in it
            (root / rel).rmdir()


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
    finish=None,
) -> tuple[list[Episode], dict[str, str]]:
    """Write the dataset at `root` (see `check_root` for when an existing one is written into); returns
    (episodes in written order, splits). `finish(folder, ordered, splits)`, when given, writes its own files (a
    card, a summary) into the finished dataset before it is moved into `root`, so they are the write's too."""
    root = Path(root).absolute()  # `--root .` has no name to put a `.partial` sibling beside
    with root_lock(root):
        check_root(root, params, overwrite)
        partial = _partial_of(root)
        if partial.exists():  # ours (checked): an interrupted write of this root, under the lock
            shutil.rmtree(partial)
        partial.mkdir(parents=True)
        (partial / PARTIAL_OWNER).write_text(json.dumps({"root": str(root), "pid": os.getpid()}))
        new = partial / "dataset"
        ordered, splits = _write(new, repo_id, episodes, fps, max_cuboids, max_cylinders, progress)
        if finish is not None:
            finish(new, ordered, splits)
        marker = {"writer": "lerobot_avoid_everything", "params": None if params is None else _as_stored(params)}
        # Whether every value written is finite: training then reads only the data files changed since the write
        # (their size or mtime differs from the table) to find a NaN (`frames.check_all_finite`).
        marker["frames_finite"] = all(
            np.isfinite(np.asarray(a, dtype=np.float64)).all()
            for e in ordered
            for a in (e.trajectory, e.target, e.cuboids, e.cylinders, *(() if e.goal is None else (e.goal,)))
        )
        marker["files"] = _file_table(new)  # the marker itself is always the writer's (`_owned_files`)
        (new / "meta" / MARKER).write_text(json.dumps(marker, indent=2))
        if overwrite and root.exists():
            shutil.rmtree(root)
        _install(new, root, partial / "replaced")
        shutil.rmtree(partial)
    return ordered, splits


def _write(
    folder: Path, repo_id: str, episodes: list[Episode], fps: int, max_cuboids: int, max_cylinders: int, progress: bool
) -> tuple[list[Episode], dict[str, str]]:
    import datasets
    from lerobot.datasets.io_utils import write_info
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    datasets.disable_progress_bars()  # one "Map" bar per saved episode otherwise; ours counts episodes
    ds = LeRobotDataset.create(
        repo_id,
        fps=fps,
        features=features(max_cuboids, max_cylinders),
        root=folder,
        robot_type=ROBOT_TYPE,
        use_videos=False,
    )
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
    return ordered, splits
