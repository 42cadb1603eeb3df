"""Data is never destroyed or silently mixed: the builders refuse a root that is not theirs, a second run on the
same root, shards of other parameters and bad reference arrays, before doing any work."""

import h5py
import numpy as np
import pytest

from dataset_builders.convert_reference import main as convert_main
from lerobot_avoid_everything.data.generation import GenerationConfig, build
from lerobot_avoid_everything.data.writer import MARKER, RootInUseError, root_lock

ONE_SCENE = {"family": "tabletop", "num_scenes": 1, "problems_per_scene": 1, "seed": 5, "expert": {"time_limit": 0.3}}


def _foreign(root):
    root.mkdir(parents=True)
    (root / "thesis.tex").write_text("days of work")
    return root / "thesis.tex"


def test_a_foreign_folder_is_refused_before_planning_and_kept(tmp_path):
    kept = _foreign(tmp_path / "mine")
    with pytest.raises(FileExistsError, match="not a dataset this builder wrote"):
        build(GenerationConfig(**ONE_SCENE), tmp_path / "mine", "local/x", progress=False)
    assert kept.read_text() == "days of work"
    assert not (tmp_path / "mine.shards").exists()  # refused before any planning
    with pytest.raises(NotADirectoryError):
        build(GenerationConfig(**ONE_SCENE), kept, "local/x", progress=False)


def test_the_builder_replaces_its_own_dataset_only_with_the_same_parameters(tmp_path):
    root = tmp_path / "ds"
    build(GenerationConfig(**ONE_SCENE), root, "local/x", progress=False)
    build(GenerationConfig(**ONE_SCENE), root, "local/x", progress=False)  # a rerun rewrites it from the shards
    assert (root / "meta" / "info.json").exists() and not (tmp_path / "ds.partial").exists()
    other = GenerationConfig(**{**ONE_SCENE, "seed": 6})
    with pytest.raises(FileExistsError, match="other parameters"):
        build(other, root, "local/x", progress=False)
    kept = _foreign(tmp_path / "theirs")
    build(GenerationConfig(**ONE_SCENE), tmp_path / "theirs", "local/x", progress=False, overwrite=True)
    assert not kept.exists() and (tmp_path / "theirs" / "meta" / "info.json").exists()


_HOLD_LOCK = """
import sys, time
from lerobot_avoid_everything.data.writer import root_lock
with root_lock(sys.argv[1], "holder"):
    print("held", flush=True)
    time.sleep(600)
"""


def test_one_lock_for_every_writer_of_a_root_held_by_another_process_and_freed_when_it_dies(tmp_path, capsys):
    import subprocess
    import sys

    root = tmp_path / "ds"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(root)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RootInUseError, match=r"another run \(holder, pid \d+\) is writing"):
            build(GenerationConfig(**ONE_SCENE), root, "local/x", progress=False)
        assert not (tmp_path / "ds.shards").exists()  # refused before any planning
        with pytest.raises(SystemExit) as exc:
            convert_main([str(_reference(tmp_path / "ref.hdf5")), "--root", str(root)])
        assert exc.value.code == 2 and "another run (holder" in capsys.readouterr().err
        from lerobot_avoid_everything.finetune.dagger import write_relabelled

        job = (None, np.zeros(7), np.zeros(7), np.zeros((2, 10)), np.zeros((1, 9)), None, None)
        with pytest.raises(RootInUseError):
            write_relabelled(root, "local/x", [job], [(np.zeros((3, 7)), "", 0.0)], "cubby", 18)
    finally:
        holder.kill()
        holder.wait()
    with root_lock(root):  # the OS freed it with the process
        pass
    assert not root.exists()


def test_a_rerun_keeps_what_the_user_added_and_renames_an_edited_card_aside(tmp_path):
    import json

    root = tmp_path / "ds"
    build(GenerationConfig(**ONE_SCENE), root, "local/x", progress=False)
    table = json.loads((root / "meta" / MARKER).read_text())["files"]
    assert {"README.md", "meta/info.json", "meta/avoid_everything.json"} <= set(table)
    (root / "notes.txt").write_text("mine")
    (root / "analysis").mkdir()
    (root / "analysis" / "plot.py").write_text("print(1)")
    (root / "README.md").write_text("my edited card")
    build(GenerationConfig(**ONE_SCENE), root, "local/x", progress=False)
    assert (root / "notes.txt").read_text() == "mine"
    assert (root / "analysis" / "plot.py").read_text() == "print(1)"
    aside = list(root.glob("README.md.user-*"))
    assert len(aside) == 1 and aside[0].read_text() == "my edited card"
    assert "local/x" in (root / "README.md").read_text()  # the card written again
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert LeRobotDataset("local/x", root=root).num_episodes >= 1
    assert not (tmp_path / "ds.partial").exists()


def test_a_partial_folder_another_writer_made_is_refused_before_planning_and_kept(tmp_path):
    partial = tmp_path / "ds.partial"
    partial.mkdir()
    (partial / "draft.txt").write_text("someone's")
    with pytest.raises(FileExistsError, match="is not an interrupted write"):
        build(GenerationConfig(**ONE_SCENE), tmp_path / "ds", "local/x", progress=False)
    assert (partial / "draft.txt").read_text() == "someone's"
    assert not (tmp_path / "ds.shards").exists()


def test_a_resume_refuses_shards_of_other_parameters_even_without_the_manifest(tmp_path):
    root = tmp_path / "ds"
    build(GenerationConfig(**ONE_SCENE), root, "local/x", progress=False)
    (tmp_path / "ds.shards" / "generation.json").unlink()
    import shutil

    shutil.rmtree(root)
    with pytest.raises(ValueError, match=r"shard_00000\.npz was made with other family"):
        build(GenerationConfig(**{**ONE_SCENE, "family": "cubby"}), root, "local/x", progress=False)


def test_padding_too_small_for_the_family_is_refused_before_planning(tmp_path):
    with pytest.raises(ValueError, match="--max-cuboids 2 is too small for cubby"):
        build(GenerationConfig(family="cubby", max_cuboids=2), tmp_path / "ds", "local/x", progress=False)
    assert not (tmp_path / "ds.shards").exists()


def _reference(path):
    rng = np.random.default_rng(0)
    n, horizon = 3, 20
    sols = np.tile(np.linspace(-0.3, 0.3, horizon)[None, :, None], (n, 1, 7)) * 0.5 + np.array(
        [0, -0.785, 0, -2.356, 0, 1.571, 0.785]
    )
    lengths = np.full(n, horizon)
    quats = np.tile([1.0, 0, 0, 0], (n, 2, 1))
    with h5py.File(path, "w") as f:
        f["global_solutions"], f["global_solutions_lengths"] = sols, lengths
        f["cuboid_centers"] = rng.uniform(-1, 1, (n, 2, 3))
        f["cuboid_dims"] = np.full((n, 2, 3), 0.1)
        f["cuboid_quaternions"] = quats
        f["cylinder_centers"] = np.zeros((n, 1, 3))
        f["cylinder_radii"] = np.zeros((n, 1, 1))
        f["cylinder_heights"] = np.zeros((n, 1, 1))
        f["cylinder_quaternions"] = np.zeros((n, 1, 4))
    return path


@pytest.mark.parametrize(
    "case, message",
    [
        ("nan", "'global_solutions' row 1 is not finite"),
        ("limits", "'global_solutions' row 2 leaves the joint limits"),
        ("quaternion", "'cuboid_quaternions' row 0 is not a unit quaternion"),
        ("length", "trajectory 1 has length 1"),
    ],
)
def test_bad_reference_arrays_are_named_and_nothing_is_written(tmp_path, capsys, case, message):
    path = tmp_path / "ref.hdf5"
    _reference(path)
    with h5py.File(path, "r+") as f:
        if case == "nan":
            f["global_solutions"][1, 4, 0] = np.nan
        elif case == "limits":
            f["global_solutions"][2, 3, 0] = 10.0
        elif case == "quaternion":
            f["cuboid_quaternions"][0, 1] = 0.0
        else:
            f["global_solutions_lengths"][1] = 1
    with pytest.raises(SystemExit) as exc:
        convert_main([str(path), "--root", str(tmp_path / "out")])
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()


def test_convert_refuses_a_foreign_root(tmp_path, capsys):
    kept = _foreign(tmp_path / "out")
    with pytest.raises(SystemExit):
        convert_main([str(_reference(tmp_path / "ref.hdf5")), "--root", str(tmp_path / "out")])
    assert "not a dataset this builder wrote" in capsys.readouterr().err and kept.exists()


def _rewrite(path, key, value):
    with h5py.File(path, "r+") as f:
        del f[key]
        f[key] = value


@pytest.mark.parametrize(
    "case, message",
    [
        ("float_length", "'global_solutions_lengths' row 1 is 12.7, not a whole number"),
        ("short_lengths", "'global_solutions_lengths' must have shape (3,), got (2,)"),
        ("negative_size", "'cuboid_dims' row 1 has a negative size"),
        ("jump", "'global_solutions' row 0 moves a joint more than --max-joint-step 0.3 rad"),
        ("two_column_dims", "'cuboid_dims' must have shape (N, K, 3), got (3, 2, 2)"),
        ("no_trajectories", "'global_solutions' holds no trajectory (N = 0)"),
        ("not_hdf5", "not an HDF5 file"),
    ],
)
def test_the_converter_checks_shapes_lengths_sizes_and_continuity_before_writing(tmp_path, capsys, case, message):
    path = _reference(tmp_path / "ref.hdf5")
    if case == "float_length":
        _rewrite(path, "global_solutions_lengths", np.array([20.0, 12.7, 20.0]))
    elif case == "short_lengths":
        _rewrite(path, "global_solutions_lengths", np.array([20, 20]))
    elif case == "negative_size":
        with h5py.File(path, "r+") as f:
            f["cuboid_dims"][1, 0, 2] = -0.1
    elif case == "jump":
        with h5py.File(path, "r+") as f:
            f["global_solutions"][0, 10:, 0] += 2.5  # still inside joint 1's limits (±2.9 rad)
    elif case == "two_column_dims":
        _rewrite(path, "cuboid_dims", np.full((3, 2, 2), 0.1))
    elif case == "no_trajectories":
        with h5py.File(path, "r+") as f:
            for key in list(f.keys()):
                value = f[key][()]
                del f[key]
                f[key] = value[:0]
    else:
        path.write_text("not hdf5 at all")
    with pytest.raises(SystemExit) as exc:
        convert_main([str(path), "--root", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    if case == "not_hdf5":
        assert str(path) in err
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()


def test_the_convert_extra_the_readme_names_installs_h5py():
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    assert any(d.startswith("h5py") for d in project["optional-dependencies"]["convert"])
    readme = (root / "README.md").read_text()
    assert 'pip install "lerobot_policy_avoid_everything[convert]"' in readme
