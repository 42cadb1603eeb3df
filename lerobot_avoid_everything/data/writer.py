"""Install LeRobotDatasets v3 of the data contract at a root, safely: the files come from `stream.DatasetStream`.

One episode per trajectory (`stream.episode_frames`). Episodes are written split by split (train, val, test),
so each split is a contiguous episode range, recorded in `meta/info.json` under `splits` as LeRobot expects.

Nothing the writer did not write is ever deleted, and a root is never left half-installed:
- `root` is resolved first (symlinks included), so the lock and every check see the folder it leads to;
- a dataset is written into `<root>.partial/dataset` (the `.partial` claimed by an owner file naming `root`; one
  without it is refused and kept);
- an existing `root` is written into only when it is empty, when it holds this writer's marker
  (`meta/avoid_everything_writer.json`) with the same parameters, or with `overwrite=True` (which replaces it and
  deletes what it held: the refusals say how many files);
- the marker lists every file the write made (size, mtime). Whatever else the old root holds (the user's files,
  and the old write's files edited since) is hard-linked into the new write at the same place (a user's file on
  a path the new write needs as `<name>.user-<time>`, with a warning; a parquet file where LeRobot reads frames
  with another), and then the two folders are swapped in one atomic step (`renameat2(RENAME_EXCHANGE)`). At any
  instant `root` is the old dataset or the new one, whole, with the user's files; an interrupted rerun's
  `.partial` is cleaned (or, after the two-rename fallback of a filesystem without the swap, completed) by the
  next write of the root;
- one lock per root (`root_lock`, a flock on `.<root>.lock` beside it) is held by every writer of a root:
  generate for its whole run, the converter, each DAgger round.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys
import time
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path

from lerobot_avoid_everything._resources import FolderInUseError, folder_lock, resolve_path
from lerobot_avoid_everything.data.stream import SPLITS, DatasetStream, Episode, EpisodeBatch, features, prepare

__all__ = ["SPLITS", "Episode", "features", "check_root", "root_lock", "write_dataset", "write_stream"]
MARKER = "avoid_everything_writer.json"  # in meta/: this writer made the dataset, from these parameters
PARTIAL_OWNER = "avoid_everything_partial.json"  # in <root>.partial/: whose interrupted write this is
# A marker written before the file table: LeRobot's own layout counts as the writer's.
LEGACY_LAYOUT = ("data", "meta", "README.md")

log = logging.getLogger(__name__)


def check_root(root: Path, params: dict | None = None, overwrite: bool = False) -> None:
    """Refuse, before any work is done, a `root` the writer may not write: not a directory, not writable, holding
    anything but this writer's dataset of the same `params` (unless `overwrite`), or with a `.partial` beside it
    that another writer made. `root` is resolved first (symlinks included): the checks, the lock and the write
    all see the folder the path leads to."""
    root = resolve_path(root, "root")
    if root.exists() and not root.is_dir():
        raise NotADirectoryError(f"dataset root {root} is a file, not a folder")
    existing = next(p for p in (root, *root.parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(f"dataset root {root}: {existing} is not writable")
    _check_partial(root)
    if overwrite or not root.exists() or not any(root.iterdir()):
        return
    marker = root / "meta" / MARKER

    def deletes() -> str:  # what the flag a refusal names would cost
        return f"--overwrite replaces it and deletes all {_count_files(root)} files under {root}"

    if not marker.is_file():
        raise FileExistsError(
            f"dataset root {root} is not empty and is not a dataset this builder wrote (no meta/{MARKER});"
            f" nothing was changed: choose a new or empty folder ({deletes()})"
        )
    try:
        written = json.loads(marker.read_text()).get("params")
    except (ValueError, AttributeError):
        raise ValueError(f"{marker} is not this writer's JSON marker; nothing was changed ({deletes()})") from None
    if params is not None and written != _as_stored(params):
        raise FileExistsError(
            f"dataset root {root} holds a dataset of other parameters ({marker}); nothing was changed:"
            f" choose another folder ({deletes()})"
        )


def _count_files(folder: Path) -> int:
    return sum(1 for p in folder.rglob("*") if not p.is_dir())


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
        # Empty: the last step of removing one (`_remove_partial`) was cut short; there is nothing in it to lose.
        ours = partial.is_dir() and not any(partial.iterdir())
    if not ours:
        raise FileExistsError(
            f"{partial} exists and is not an interrupted write of {root} (no {PARTIAL_OWNER} naming it);"
            " nothing was changed: move it away or choose another root"
        )


def _as_stored(params: dict) -> dict:
    return json.loads(json.dumps(params, default=str))  # tuples as lists, as the marker holds them


RootInUseError = FolderInUseError  # another process holds the root's lock


def root_lock(root: Path, who: str | None = None):
    """Hold the one lock of `root` for the block (`_resources.folder_lock`): a second writer of the same root
    (another generate, a converter, a DAgger round) is refused at once, naming the holder. The OS releases it
    when the process dies; the empty `.<root>.lock` file stays beside the root."""
    return folder_lock(root, who, "root")


def _file_table(folder: Path) -> dict[str, list[int]]:
    table = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            st = path.stat()
            table[path.relative_to(folder).as_posix()] = [st.st_size, st.st_mtime_ns]
    return table


def _write_id(root: Path) -> str | None:
    try:
        return json.loads((root / "meta" / MARKER).read_text()).get("write_id")
    except (OSError, ValueError, AttributeError):
        return None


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


def _users_entries(root: Path) -> list[Path]:
    """What in `root` is not the last write's, unchanged: the user's files, links and empty folders (relative)."""
    owned = _owned_files(root)
    entries = []
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.is_dir() and not path.is_symlink():
            if not any(path.iterdir()):
                entries.append(Path(rel))
            continue
        if rel in owned and path.is_file() and not path.is_symlink():
            recorded, st = owned[rel], path.stat()
            if recorded is None or [st.st_size, st.st_mtime_ns] == list(recorded):
                continue  # the old write's own file, unchanged: replaced by the new write
        entries.append(Path(rel))
    return entries


def _carry(old: Path, new: Path, entries: list[Path], stamp: str) -> None:
    """Put the user's `entries` of `old` into the finished write `new` at the same places, as hard links (a copy
    where the filesystem has none): before the swap the user's files are in the old root, after it in the new one,
    never only in the `.partial`. One on a path the new write needs is named `<name>.user-<stamp>`."""
    for rel in entries:
        src, dest = old / rel, new / rel
        if src.is_dir() and not src.is_symlink():
            dest.mkdir(parents=True, exist_ok=True)
            continue
        if dest.exists() or dest.is_symlink():
            dest = dest.with_name(f"{dest.name}.user-{stamp}")
            log.warning("%s was changed or added after the last write: kept as %s", src, old / dest.relative_to(new))
        dest.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dest)
        else:
            try:
                os.link(src, dest)
            except OSError:
                shutil.copy2(src, dest)
        if _read_by_lerobot(rel):
            log.warning(
                "%s is not part of this dataset but LeRobot reads every parquet file under data/ and meta/episodes/:"
                " move it out of the dataset, or LeRobot will load frames that meta/ does not announce",
                old / rel,
            )


def _read_by_lerobot(rel: Path) -> bool:
    parts = rel.parts
    return rel.suffix == ".parquet" and (parts[0] == "data" or parts[:2] == ("meta", "episodes"))


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux `renameat2(RENAME_EXCHANGE)`); False where the OS or the
    filesystem cannot, and nothing moved."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    import errno

    fn = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if fn is None:
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


INSTALL_JOURNAL = "install.json"  # in <root>.partial/: the write being installed, and where the old tree goes


def _install(new: Path, root: Path, partial: Path, overwrite: bool) -> None:
    """Put the finished write `new` in place of `root` so that at every instant `root` is the old dataset or the
    new one, each complete: the user's files are linked into `new`, the journal names the write, and the two
    folders are swapped in one step (`_exchange`; elsewhere two renames, which `_recover` completes if they are
    interrupted between them). With `overwrite` nothing of the old root is carried."""
    if not root.exists() or (root.is_dir() and not any(root.iterdir())):
        os.replace(new, root)
        return
    if not overwrite:
        _carry(root, new, _users_entries(root), time.strftime("%Y%m%d-%H%M%S"))
    if _exchange(new, root):
        return  # the old tree is now in the `.partial`, removed with it
    _write_json_atomic(partial / INSTALL_JOURNAL, {"write_id": _write_id(new)})
    os.replace(root, partial / "old")
    os.replace(new, root)


def _write_json_atomic(path: Path, value: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value))
    os.replace(tmp, path)


def _recover(root: Path) -> None:
    """Under the root's lock, before a write: finish or discard this root's interrupted write. A write stopped
    before its swap leaves the old root whole: its `.partial` is removed. One stopped between the two renames of
    the fallback (no `root`, the new write complete in the `.partial`) is moved into place."""
    partial = _partial_of(root)
    if not partial.exists():
        return
    _check_partial(root)
    journal = partial / INSTALL_JOURNAL
    if journal.is_file() and not root.exists():
        wid = json.loads(journal.read_text())["write_id"]
        if _write_id(partial / "dataset") == wid:
            os.replace(partial / "dataset", root)
            log.warning("finished installing the interrupted write of %s", root)
    _remove_partial(partial)


def _remove_partial(partial: Path) -> None:
    """Delete a `.partial`, its owner file last: stopped halfway, it is still recognised as this root's."""
    owner = partial / PARTIAL_OWNER
    for child in partial.iterdir():
        if child != owner:
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    owner.unlink(missing_ok=True)
    partial.rmdir()


def write_stream(
    root: Path,
    repo_id: str,
    fps: int,
    max_cuboids: int,
    max_cylinders: int,
    batches: Iterable[EpisodeBatch],
    params: dict | None = None,
    overwrite: bool = False,
    finish: Callable[[Path, DatasetStream], None] | None = None,
) -> DatasetStream:
    """Write the dataset at `root` from `batches` as they come (see `check_root` for when an existing root is
    written into): each batch is written before the next is asked for, so a generator that plans as it yields
    (`generation.build`) overlaps planning and writing. `finish(folder, stream)`, when given, writes its own files
    (a card, a summary) into the finished dataset before it is moved into `root`, so they are the write's too.
    Returns the closed stream (its `splits`, `scene_index`, counts)."""
    root = resolve_path(root, "root")
    with root_lock(root):
        _recover(root)
        check_root(root, params, overwrite)
        partial = _partial_of(root)
        partial.mkdir(parents=True)
        (partial / PARTIAL_OWNER).write_text(json.dumps({"root": str(root), "pid": os.getpid()}))
        new = partial / "dataset"
        stream = DatasetStream(new, repo_id, fps, max_cuboids, max_cylinders)
        for batch in batches:
            stream.append(batch)
        stream.close()
        if finish is not None:
            finish(new, stream)
        marker = {
            "writer": "lerobot_avoid_everything",
            "params": None if params is None else _as_stored(params),
            "write_id": uuid.uuid4().hex,
            # Whether every value written is finite: training then reads only the data files changed since the
            # write (their size or mtime differs from the table) to find a NaN (`frames.check_all_finite`).
            "frames_finite": stream.finite,
        }
        marker["files"] = _file_table(new)  # the marker itself is always the writer's (`_owned_files`)
        (new / "meta" / MARKER).write_text(json.dumps(marker, indent=2))
        _install(new, root, partial, overwrite)
        _remove_partial(partial)
    return stream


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
    finish: Callable[[Path, DatasetStream], None] | None = None,
    batch_size: int = 256,
) -> dict[str, str]:
    """`write_stream` of episodes held in memory (the converter's, a DAgger round's), in batches of `batch_size`
    (their statistics computed here); returns the splits."""
    from tqdm import tqdm

    ordered = [e for split in SPLITS for e in episodes if e.split == split]

    def batches():
        with tqdm(total=len(ordered), desc="writing episodes", disable=not progress, unit="ep") as bar:
            for start in range(0, len(ordered), batch_size):
                chunk = ordered[start : start + batch_size]
                yield prepare(chunk, fps, max_cuboids, max_cylinders)
                bar.update(len(chunk))

    stream = write_stream(root, repo_id, fps, max_cuboids, max_cylinders, batches(), params, overwrite, finish)
    return stream.splits
