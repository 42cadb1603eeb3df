"""Data is never destroyed or silently mixed: the builders refuse a root that is not theirs, a second run on the
same root, shards of other parameters and bad reference arrays, before doing any work."""

import h5py
import numpy as np
import pytest

from dataset_builders.convert_reference import main as convert_main
from lerobot_avoid_everything.data.generation import GenerationConfig, _exclusive, build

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


def test_a_second_run_on_the_same_root_refuses(tmp_path):
    shards = tmp_path / "ds.shards"
    shards.mkdir()
    with _exclusive(shards / "generation.lock"), pytest.raises(RuntimeError, match="another generate run"):
        build(GenerationConfig(**ONE_SCENE), tmp_path / "ds", "local/x", progress=False)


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
