"""Reinstalling a dataset is atomic (issue 35): a rerun killed at any file operation of its install, in turn,
leaves the old dataset or the new one, whole and loadable, with every file of the user's; the same write then
completes. Also: what a rerun keeps, and what it warns about."""

import logging
import os
import shutil

import numpy as np
import pytest

from lerobot_avoid_everything.data import writer as W
from lerobot_avoid_everything.data.frames import read_frames
from lerobot_avoid_everything.data.writer import Episode, write_dataset
from lerobot_avoid_everything.robot import constants as C

USER_FILES = {"notes.txt": "mine", "analysis/plot.py": "print(1)", "meta/my_notes.md": "# notes"}
# Every call that changes the filesystem during an install (and the removal of its `.partial`).
OPS = ("link", "symlink", "mkdir", "makedirs", "replace", "rename", "unlink", "remove", "rmdir")


def _episodes(shift: float, n: int = 2) -> list[Episode]:
    traj = np.linspace(C.NEUTRAL_CONFIG, C.NEUTRAL_CONFIG + shift, 6)
    target = np.array([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0])
    box = np.array([[0.6, 0.0, 0.2, 1, 0, 0, 0, 0.2, 0.2, 0.2]])
    return [Episode(traj + 0.01 * i, target, box, np.zeros((0, 9)), "tabletop/drill") for i in range(n)]


def _write(root, shift: float) -> None:
    write_dataset(root, "local/install", _episodes(shift), 18, 4, 2, progress=False, params={"drill": 1})


def _actions(root) -> bytes:
    return read_frames(root)["action"].tobytes()


def _killed_at(k: int, root, shift: float, exchange: bool) -> int:
    """Run the write in a forked child that dies like `kill -9` (`os._exit`: no `finally`, no `atexit`) just
    before the k-th file operation of its install; its exit code (0: the install has fewer operations)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            count = [0]

            def counted(fn):
                def call(*args, **kwargs):
                    count[0] += 1
                    if count[0] == k:
                        os._exit(137)
                    return fn(*args, **kwargs)

                return call

            install = W._install

            def install_counted(*args, **kwargs):
                for name in OPS:
                    setattr(os, name, counted(getattr(os, name)))
                W._exchange = counted(W._exchange if exchange else lambda a, b: False)
                return install(*args, **kwargs)

            W._install = install_counted
            _write(root, shift)
            os._exit(0)
        except BaseException:
            os._exit(1)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


@pytest.mark.parametrize("exchange", [True, False], ids=["atomic swap", "two renames"])
def test_a_rerun_killed_at_every_file_of_its_install_leaves_a_whole_dataset_and_resumes(tmp_path, exchange):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    pristine = tmp_path / "pristine"
    _write(pristine, 0.1)
    for rel, text in USER_FILES.items():
        (pristine / rel).parent.mkdir(parents=True, exist_ok=True)
        (pristine / rel).write_text(text)
    (pristine / "scratch").mkdir()  # an empty folder of the user's
    _write(tmp_path / "reference_new", 0.2)
    old, new = _actions(pristine), _actions(tmp_path / "reference_new")
    root = tmp_path / "ds"
    seen = []
    for k in range(1, 200):
        if root.exists():
            shutil.rmtree(root)
        shutil.rmtree(tmp_path / "ds.partial", ignore_errors=True)
        shutil.copytree(pristine, root, symlinks=True)  # copy2: sizes and mtimes as the marker recorded them
        code = _killed_at(k, root, 0.2, exchange)
        if code == 0:
            break
        assert code == 137, f"the write failed before operation {k} (exit {code})"
        if not exchange and not root.exists():
            # Between the fallback's two renames: no root, the journal and the whole new write in the `.partial`;
            # the next write of the root moves it into place before anything else.
            seen.append("between")
            _write(root, 0.2)
            assert _actions(root) == new and all((root / r).read_text() == t for r, t in USER_FILES.items())
            continue
        # Whatever instant it stopped at: the old dataset or the new one, loadable, with the user's files.
        state = _actions(root)
        assert state in (old, new), f"killed before operation {k}: a mix of the two writes"
        seen.append("old" if state == old else "new")
        assert len(LeRobotDataset("local/install", root=root)) == 12
        for rel, text in USER_FILES.items():
            assert (root / rel).read_text() == text, f"killed before operation {k}: {rel} is not in the root"
        assert (root / "scratch").is_dir()
        # The same write again: it completes, and leaves nothing behind.
        _write(root, 0.2)
        assert _actions(root) == new
        assert all((root / rel).read_text() == text for rel, text in USER_FILES.items())
        assert not (tmp_path / "ds.partial").exists()
        assert not list(root.rglob("*.user-*"))  # nothing of the user's stood on a path of the write
    assert code == 0, "the install never finished"
    assert len(seen) >= 8 and {"old", "new"} <= set(seen), seen
    assert seen.count("between") == (0 if exchange else 1), seen  # the one instant a filesystem without the swap has


def test_a_rerun_keeps_a_stray_parquet_file_and_says_lerobot_will_read_it(tmp_path, caplog):
    root = tmp_path / "ds"
    _write(root, 0.1)
    stray = root / "data" / "chunk-000" / "extra.parquet"
    shutil.copy(next((root / "data").rglob("file-*.parquet")), stray)
    with caplog.at_level(logging.WARNING, logger=W.__name__):
        _write(root, 0.2)
    assert stray.exists()
    assert any("extra.parquet" in r.getMessage() and "LeRobot reads" in r.getMessage() for r in caplog.records)


def test_a_user_file_on_a_path_of_the_new_write_is_kept_beside_it(tmp_path, caplog):
    root = tmp_path / "ds"
    _write(root, 0.1)
    stats = root / "meta" / "stats.json"
    stats.write_text("{}")  # the write's file, edited since: the user's now
    with caplog.at_level(logging.WARNING, logger=W.__name__):
        _write(root, 0.2)
    (aside,) = (root / "meta").glob("stats.json.user-*")
    assert aside.read_text() == "{}"
    assert stats.read_text() != "{}"
    assert any("kept as" in r.getMessage() for r in caplog.records)


def test_refusing_a_foreign_root_says_what_overwrite_would_delete(tmp_path):
    root = tmp_path / "mine"
    (root / "sub").mkdir(parents=True)
    (root / "a.txt").write_text("a")
    (root / "sub" / "b.txt").write_text("b")
    with pytest.raises(FileExistsError, match=r"--overwrite replaces it and deletes all 2 files under"):
        _write(root, 0.1)
    assert (root / "a.txt").exists() and (root / "sub" / "b.txt").exists()
