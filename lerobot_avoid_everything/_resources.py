"""What every command checks before its work starts: its paths, its outputs, its device, its renderer, its Hub.

- Paths are resolved (`~`, relative parts and symlinks) before anything is decided with them (a lock, a
  `.partial`, an overwrite), so two spellings of one folder are one folder; an empty path is refused, never read
  as the current folder.
- An output that is, or contains, one of the inputs is refused, and so is an input given twice.
- Output folders and log files must be of the right kind and writable; one run at a time holds an output folder
  (`folder_lock`, a flock the OS releases when the process dies).
- The device must exist, MuJoCo's rendering backend must open a context, a Hub repo id must pass
  `huggingface_hub`'s own validator, and the Hub must be reachable before a run that will push writes anything.

Every refusal is a `USER_ERRORS` exception (or `ResourceError`) whose message names the flag (a backticked field,
see `_cli.flag_names`) and the value, so a command line turns it into its one line.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterable
from pathlib import Path


class ResourceError(RuntimeError):
    """A resource the run needs is missing or unusable (a device, the renderer, the Hub, a held lock)."""


class CorruptFileError(ResourceError):
    """A file the run reads is truncated or corrupt (named in the message)."""


class FolderInUseError(ResourceError):
    """Another process holds the folder's lock."""


def resolve_path(value: str | os.PathLike | None, name: str) -> Path:
    """`value` as an absolute path with every symlink resolved; `ValueError` naming `name` when it is empty."""
    if value is None or not str(value).strip():
        raise ValueError(f"`{name}` is empty: give a path (use `.` for the current folder)")
    return Path(os.path.expanduser(os.fspath(value))).resolve()


def check_distinct(paths: Iterable[Path], name: str) -> None:
    """No path twice (compared resolved)."""
    seen: dict[Path, int] = {}
    for i, p in enumerate(paths):
        if p in seen:
            raise ValueError(f"`{name}` gives {p} twice (entries {seen[p] + 1} and {i + 1}): each input counts once")
        seen[p] = i


def check_output_apart(output: Path, inputs: Iterable[Path], out_name: str, in_name: str) -> None:
    """`output` (resolved) is not one of `inputs` and holds none of them: writing or replacing it must never
    touch what the run reads."""
    for p in inputs:
        if p == output or output in p.parents:
            what = "is" if p == output else "contains"
            raise ValueError(f"`{out_name}` {output} {what} the input {p} ({in_name}): choose an output elsewhere")


def check_output_dir(path: Path, name: str) -> Path:
    """A folder the run may create or write into (resolved): not a file, and its nearest existing ancestor
    writable."""
    path = resolve_path(path, name)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"`{name}` {path} is a file, not a folder")
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        raise NotADirectoryError(f"`{name}` {path}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(f"`{name}` {path}: {existing} is not writable")
    return path


def check_output_file(path: Path, name: str) -> Path:
    """A file the run may create or replace (resolved): not a folder, its folder creatable and writable."""
    path = resolve_path(path, name)
    if path.is_dir():
        raise IsADirectoryError(f"`{name}` {path} is a folder, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise PermissionError(f"`{name}` {path} is not writable")
    check_output_dir(path.parent, name)
    return path


@contextlib.contextmanager
def folder_lock(folder: Path, who: str | None = None, name: str = "root"):
    """Hold the one lock of `folder` (resolved; `.<name>.lock` beside it) for the block: a second run on the same
    folder is refused at once, naming the holder. One process may nest it. The OS releases it when the process
    dies, so a killed run never leaves a stale lock."""
    import fcntl

    folder = resolve_path(folder, name)
    path = folder.with_name(f".{folder.name}.lock")
    key = str(path)
    if _HELD.get(key):
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
    if path.is_dir() or (path.exists() and not path.is_file()):
        raise FileExistsError(f"the lock file {path} of `{name}` {folder} is not a file: move it away")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "pid ?"
            raise FolderInUseError(
                f"another run ({holder}) is writing {folder}; wait for it to finish or choose another `{name}`"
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


_HELD: dict[str, int] = {}  # lock path -> depth, so one process may nest a lock (generate around the writer)


def check_repo_id(repo_id: str, name: str = "repo_id") -> str:
    """A Hub repo id `huggingface_hub` accepts (`namespace/name`, or `name`)."""
    from huggingface_hub.errors import HFValidationError
    from huggingface_hub.utils import validate_repo_id

    if not isinstance(repo_id, str):
        raise TypeError(f"`{name}` must be a string, got {type(repo_id).__name__}")
    try:
        validate_repo_id(repo_id)
    except HFValidationError as exc:
        raise ValueError(f"`{name}` {repo_id!r} is not a Hub repo id: {' '.join(str(exc).split())}") from None
    return repo_id


def check_hub_reachable(repo_id: str, name: str = "push_to_hub") -> None:
    """The Hub answers and a token is set, before a run that will push writes anything."""
    from huggingface_hub import constants

    if constants.HF_HUB_OFFLINE:
        raise ResourceError(f"`{name}`: HF_HUB_OFFLINE is set, so {repo_id} cannot be pushed; nothing was written")
    from huggingface_hub import HfApi

    try:
        HfApi().whoami()
    except Exception as exc:  # no token, a bad token or no network: all mean the push would fail at the end
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise ResourceError(
            f"`{name}`: the Hub cannot be reached or refuses the token ({type(exc).__name__}: {reason});"
            " log in with `hf auth login` or drop the push; nothing was written"
        ) from None


def check_device(device: str, name: str = "device") -> str:
    """A torch device that exists on this machine."""
    import torch

    try:
        d = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"`{name}` {device!r} is not a torch device (cpu, cuda, cuda:1, mps)") from None
    if d.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ResourceError(f"`{name}` {device!r}: this machine has no CUDA device (use cpu)")
        if d.index is not None and d.index >= count:
            raise ResourceError(f"`{name}` {device!r}: this machine has {count} CUDA device(s), 0..{count - 1}")
    elif d.type == "mps" and not torch.backends.mps.is_available():
        raise ResourceError(f"`{name}` {device!r}: MPS is not available on this machine (use cpu)")
    return device


def check_rendering() -> None:
    """MuJoCo's rendering backend (`MUJOCO_GL`, EGL unless set) opens an offscreen context and renders a frame."""
    import warnings

    backend = os.environ.get("MUJOCO_GL", "(unset)")
    try:
        with warnings.catch_warnings():  # GLFW warns once per failed call: the one line below says it all
            warnings.simplefilter("ignore")
            import mujoco

            model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
            renderer = mujoco.Renderer(model, 16, 16)
            try:
                renderer.update_scene(mujoco.MjData(model))
                renderer.render()
            finally:
                renderer.close()
    except Exception as exc:
        reason = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise ResourceError(
            f"MuJoCo cannot render with MUJOCO_GL={backend} ({type(exc).__name__}: {reason}); unset MUJOCO_GL"
            " (the package picks egl) or set it to egl or osmesa"
        ) from None
