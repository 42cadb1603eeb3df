"""Issue 35's rules, each on cases of its own: paths resolved before anything is decided, outputs and resources
checked before work starts, finished work kept as it finishes, every failure of a command line one line.
(The atomic reinstall, rule 2, is tests/dataset_builders/test_install.py.)"""

import contextlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from lerobot_avoid_everything.data.writer import Episode, RootInUseError, write_dataset
from lerobot_avoid_everything.robot import constants as C


def _one_line(capsys, main, argv, *expected, status=2) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == status, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for text in expected:
        assert text in err, err
    return err


def _episodes() -> list[Episode]:
    traj = np.linspace(C.NEUTRAL_CONFIG, C.NEUTRAL_CONFIG + 0.1, 5)
    box = np.array([[0.6, 0.0, 0.2, 1, 0, 0, 0, 0.2, 0.2, 0.2]])
    return [Episode(traj, np.array([0.5, 0, 0.4, 0, 1, 0, 0]), box, np.zeros((0, 9)), "tabletop/x")]


_HOLD = """
import sys, time
from lerobot_avoid_everything._resources import folder_lock
with folder_lock(sys.argv[1], "holder", sys.argv[2]):
    print("held", flush=True)
    time.sleep(600)
"""


@contextlib.contextmanager
def _held_elsewhere(folder, name="root"):
    """`folder`'s lock held by another process for the block."""
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(folder), name], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        yield
    finally:
        holder.kill()
        holder.wait()


# -- rule 1: paths are resolved before anything is decided ---------------------------------------------------
def test_a_second_spelling_of_a_locked_root_is_the_same_root(tmp_path):
    real = tmp_path / "data" / "ds"
    real.mkdir(parents=True)
    (tmp_path / "link").symlink_to(tmp_path / "data")  # a symlinked parent
    (tmp_path / "ds_link").symlink_to(real)  # a symlink to the root itself
    with _held_elsewhere(real):
        for spelling in (tmp_path / "link" / "ds", tmp_path / "ds_link", tmp_path / "data" / "x" / ".." / "ds"):
            with pytest.raises(RootInUseError, match="holder"):
                write_dataset(spelling, "local/x", _episodes(), 18, 4, 2, progress=False)
    assert not any(real.iterdir())


@pytest.mark.parametrize("empty", ["", "  "])
def test_an_empty_root_is_refused_never_read_as_the_current_folder(tmp_path, monkeypatch, empty):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="`root` is empty"):
        write_dataset(empty, "local/x", _episodes(), 18, 4, 2, progress=False)
    assert not any(tmp_path.iterdir())


def test_the_converter_refuses_an_output_that_holds_its_input_and_an_input_given_twice(tmp_path, capsys):
    from dataset_builders.convert_reference import main

    ref = tmp_path / "refs" / "cubby_train.hdf5"
    ref.parent.mkdir()
    ref.write_bytes(b"not read")
    (tmp_path / "alias.hdf5").symlink_to(ref)
    _one_line(capsys, main, [str(ref), "--root", str(tmp_path), "--overwrite"], "--root", "contains the input")
    _one_line(capsys, main, [str(ref), "--root", str(ref), "--overwrite"], "--root", "is the input")
    _one_line(capsys, main, [str(ref), str(tmp_path / "alias.hdf5"), "--root", str(tmp_path / "out")], "twice")
    _one_line(capsys, main, [str(ref), "--root", ""], "--root is empty")
    assert ref.read_bytes() == b"not read" and not (tmp_path / "out").exists()


# -- rule 3: every output and every resource is checked before work starts -------------------------------------
def test_evaluation_checks_its_output_folder_and_device_before_any_method(tmp_path, capsys):
    from lerobot_avoid_everything.evaluation.__main__ import main

    afile = tmp_path / "results"
    afile.write_text("")
    expert = ["--methods", "expert", "--num-problems", "1"]
    _one_line(capsys, main, [*expert, "--output-dir", str(afile)], "--output-dir", "is a file")
    _one_line(capsys, main, [*expert, "--output-dir", ""], "--output-dir is empty")
    _one_line(capsys, main, [*expert, "--output-dir", str(afile / "sub")], "is a file, not a folder")
    if not __import__("torch").cuda.is_available():
        ckpt = str(__import__("lerobot_avoid_everything.checkpoints", fromlist=["x"]).cpu_checkpoint())
        argv = ["--methods", "expert", "policy", "--policy-path", ckpt, "--device", "cuda:0"]
        _one_line(capsys, main, [*argv, "--output-dir", str(tmp_path / "e")], "--device 'cuda:0'", "no CUDA")
    _one_line(capsys, main, [*expert, "--dataset-root", str(tmp_path), "--family", "dresser"], "--family is not used")
    data = tmp_path / "ds"
    write_dataset(data, "local/x", _episodes(), 18, 4, 2, progress=False)
    info = json.loads((data / "meta" / "info.json").read_text())
    (data / "meta" / "info.json").write_text(json.dumps({**info, "splits": {"test": "0:1"}}))
    _one_line(capsys, main, [*expert, "--dataset-root", str(data), "--output-dir", str(tmp_path)], "contains the input")
    assert afile.read_text() == "" and not (tmp_path / "e").exists()


def test_one_evaluation_at_a_time_holds_an_output_folder(tmp_path, capsys):
    from lerobot_avoid_everything.evaluation.__main__ import main

    out = tmp_path / "eval"
    with _held_elsewhere(out, "output_dir"):
        argv = ["--methods", "expert", "--num-problems", "1", "--family", "tabletop", "--output-dir", str(out)]
        _one_line(capsys, main, argv, "another run (holder", "--output-dir")
    assert not (out / "results.json").exists()


def test_a_renderer_that_cannot_open_is_named_before_any_method(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "glx", "DISPLAY": ""}
    env.pop("PYOPENGL_PLATFORM", None)
    cmd = [sys.executable, "-m", "lerobot_avoid_everything.evaluation", "--methods", "expert", "--obs-type"]
    cmd += ["depth", "--num-problems", "1", "--output-dir", str(tmp_path / "e")]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    lines = [line for line in r.stderr.strip().splitlines() if "WARNING" not in line[:40]]
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(lines) == 1 and "MUJOCO_GL=glx" in lines[0] and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "expert:" not in r.stdout  # no problem was planned first


def test_generate_checks_the_repo_id_and_the_hub_before_planning(tmp_path, capsys, monkeypatch):
    from dataset_builders.generate import main

    root = tmp_path / "ds"
    base = ["--root", str(root), "--num-scenes", "1", "--problems-per-scene", "1"]
    _one_line(capsys, main, [*base, "--repo-id", "me/bad id!"], "--repo-id 'me/bad id!' is not a Hub repo id")
    _one_line(capsys, main, [*base, "--repo-id", "me/ok", "--push-to-hub"], "HF_HUB_OFFLINE", "nothing was written")
    assert not any(tmp_path.iterdir())


def test_reach_refuses_a_log_path_that_is_a_folder_and_an_infinite_rate_before_connecting(tmp_path, capsys):
    from lerobot_avoid_everything.checkpoints import cpu_checkpoint
    from lerobot_avoid_everything.real.reach import main

    base = ["--dry_run=true", f"--policy_path={cpu_checkpoint()}"]
    _one_line(capsys, main, [*base, f"--log_file={tmp_path}"], "--log_file", "is a folder")
    _one_line(capsys, main, [*base, "--rate_hz=inf"], "--rate_hz must be in [1, 1000]")
    assert list(tmp_path.iterdir()) == []


def test_a_lock_path_that_is_a_folder_is_named(tmp_path):
    (tmp_path / ".ds.lock").mkdir()
    with pytest.raises(FileExistsError, match=r"lock file .*\.ds\.lock of `root` .* is not a file"):
        write_dataset(tmp_path / "ds", "local/x", _episodes(), 18, 4, 2, progress=False)


# -- rule 4: finished work is kept as it finishes ----------------------------------------------------------------
def test_a_problem_without_an_admissible_goal_is_counted_and_named_not_fatal(tmp_path, monkeypatch):
    from lerobot_avoid_everything.evaluation import runner

    problems = runner.fresh_problems("tabletop", 3, 5)
    problems[1].target = np.array([3.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0])  # 3 m away: out of reach
    s = runner.EvalSettings(methods=("expert",), family="tabletop", num_problems=3, seed=5, render_episodes=0)
    s.output_dir = str(tmp_path / "e")
    monkeypatch.setattr(runner, "fresh_problems", lambda family, n, seed: problems)
    results = runner.evaluate(s, progress=lambda m: None)
    (skipped,) = results["skipped_problems"]
    assert skipped["index"] == 1 and "out of reach" in skipped["reason"]
    assert results["methods"]["expert"]["summary"]["n"] == 2
    assert json.loads((tmp_path / "e" / "results.json").read_text())["skipped_problems"][0]["index"] == 1


def test_an_evaluation_that_dies_mid_method_keeps_the_problems_done(tmp_path):
    from lerobot_avoid_everything.evaluation import runner

    s = runner.EvalSettings(methods=("expert",), family="tabletop", num_problems=3, seed=7, render_episodes=0)
    s.output_dir = str(tmp_path / "e")
    calls = []

    def progress(msg):
        calls.append(msg)
        if "expert: 3/3" in msg:
            raise KeyboardInterrupt  # a user's Ctrl-C on the last problem

    with pytest.raises(KeyboardInterrupt):
        runner.evaluate(s, progress=progress)
    kept = json.loads((tmp_path / "e" / "results.json").read_text())
    assert kept["running"]["method"] == "expert" and kept["running"]["done"] == 2
    assert len(kept["running"]["episodes"]) == 2


# -- rule 5: every command line ends a failure in one line ---------------------------------------------------
def test_corrupt_generation_files_are_named_on_one_line(tmp_path, capsys):
    from dataset_builders.generate import main

    argv = ["--root", str(tmp_path / "ds"), "--num-scenes", "2", "--problems-per-scene", "1", "--family", "tabletop"]
    shards = tmp_path / "ds.shards"
    shards.mkdir()
    (shards / "generation.json").write_text("{ not json")
    _one_line(capsys, main, argv, "generation.json", "not valid JSON")
    (shards / "generation.json").unlink()
    (shards / "shard_00000.npz").write_bytes(b"")
    _one_line(capsys, main, argv, "shard_00000.npz is truncated or corrupt", "delete it")


def test_an_hdf5_group_where_an_array_belongs_is_named(tmp_path, capsys):
    import h5py

    from dataset_builders.convert_reference import OBSTACLE_KEYS, main

    path = tmp_path / "ref.hdf5"
    with h5py.File(path, "w") as f:
        f["global_solutions"] = np.zeros((2, 5, 7))
        f["global_solutions_lengths"] = np.full(2, 5)
        for k in OBSTACLE_KEYS:
            f.create_group(k) if k == "cuboid_dims" else f.create_dataset(k, data=np.zeros((2, 1, 3)))
    _one_line(capsys, main, [str(path), "--root", str(tmp_path / "out")], "'cuboid_dims' is an HDF5 group")


def test_a_batch_of_no_rows_names_its_key(scene_policy):
    import torch

    batch = {"observation.state": torch.zeros(0, 7), "observation.target": torch.zeros(0, 7)}
    with pytest.raises(ValueError, match=r"`observation.state` holds 0 rows"):
        scene_policy().select_action(batch)


def test_pushing_a_checkpoint_checks_the_repo_id_and_the_hub_first(capsys):
    from lerobot_avoid_everything.checkpoints import cpu_checkpoint
    from lerobot_avoid_everything.policy.push import main

    _one_line(capsys, main, [str(cpu_checkpoint()), "--repo-id", "bad id"], "--repo-id 'bad id' is not a Hub repo id")
    _one_line(capsys, main, [str(cpu_checkpoint()), "--repo-id", "me/ae"], "HF_HUB_OFFLINE")


def test_finetune_with_a_push_checks_the_hub_before_training(tmp_path, run_module):
    from lerobot_avoid_everything.checkpoints import cpu_checkpoint

    args = [f"--policy.path={cpu_checkpoint()}", "--dataset.repo_id=local/x", f"--dataset.root={tmp_path / 'd'}"]
    args += [f"--output_dir={tmp_path / 'run'}", "--policy.push_to_hub=true", "--policy.repo_id=me/ae"]
    r = run_module("lerobot_avoid_everything.finetune", args, timeout=300)
    lines = [line for line in r.stderr.strip().splitlines() if "INFO" not in line[:40] and "WARNING" not in line[:40]]
    assert r.returncode == 2 and len(lines) == 1 and "HF_HUB_OFFLINE" in lines[0], r.stderr[-2000:]
    assert not (tmp_path / "run").exists()


def test_a_truncated_data_file_is_named_on_one_line(tmp_path, capsys):
    from lerobot_avoid_everything.evaluation.__main__ import main

    root = tmp_path / "ds"
    write_dataset(root, "local/x", _episodes() * 2, 18, 4, 2, progress=False)
    info = json.loads((root / "meta" / "info.json").read_text())
    info["splits"] = {"test": "0:2"}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    (data,) = (root / "data").rglob("*.parquet")
    data.write_bytes(data.read_bytes()[:100])
    argv = ["--methods", "expert", "--dataset-root", str(root), "--output-dir", str(tmp_path / "e")]
    _one_line(capsys, main, argv, str(data), "not a readable parquet file")


def test_a_push_that_fails_after_the_write_is_one_line_and_keeps_the_dataset(tmp_path, capsys, monkeypatch):
    import dataset_builders.generate as generate

    def refused(*args, **kwargs):
        raise ConnectionError("the network went down")

    monkeypatch.setattr(generate, "check_hub_reachable", lambda repo_id, name: None)
    monkeypatch.setattr(generate, "push", refused)
    root = tmp_path / "ds"
    argv = ["--root", str(root), "--family", "tabletop", "--num-scenes", "1", "--problems-per-scene", "1"]
    with pytest.raises(SystemExit) as exc:
        generate.main([*argv, "--repo-id", "me/ds", "--push-to-hub"])
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]  # after the progress bars of the build
    assert exc.value.code == 1 and "Traceback" not in err, err
    assert "the network went down" in last and "rerun the same command" in last, last
    assert (root / "meta" / "info.json").exists()
