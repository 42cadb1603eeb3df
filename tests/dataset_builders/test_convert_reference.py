import h5py
import numpy as np
import pytest
import torch

from dataset_builders.convert_reference import main as convert_main
from dataset_builders.convert_reference import read_reference
from lerobot_avoid_everything.robot import constants as C


def _write(path, layout: str, n=3, horizon=60, k=4, m=2, rng=None):
    rng = rng or np.random.default_rng(0)
    sols = np.zeros((n, horizon, 7))
    lengths = rng.integers(5, horizon, n)
    for i in range(n):
        a = C.NEUTRAL_CONFIG + rng.uniform(-0.2, 0.2, 7)
        b = C.NEUTRAL_CONFIG + rng.uniform(-0.2, 0.2, 7)
        traj = np.linspace(a, b, lengths[i])
        sols[i, : lengths[i]] = traj
        sols[i, lengths[i] :] = traj[-1]  # edge padding
    with h5py.File(path, "w") as f:
        if layout == "avoid_everything":
            f["global_solutions"] = sols
            f["global_solutions_lengths"] = lengths
        else:
            f["hybrid_solutions"] = sols
        dims = rng.uniform(0.05, 0.3, (n, k, 3))
        dims[:, -1] = 0.0  # a padding row
        f["cuboid_centers"] = rng.uniform(-1, 1, (n, k, 3))
        f["cuboid_dims"] = dims
        f["cuboid_quaternions"] = np.tile([1.0, 0, 0, 0], (n, k, 1))
        f["cylinder_centers"] = rng.uniform(-1, 1, (n, m, 3))
        f["cylinder_radii"] = rng.uniform(0.02, 0.1, (n, m, 1))
        f["cylinder_heights"] = rng.uniform(0.05, 0.3, (n, m, 1))
        f["cylinder_quaternions"] = np.tile([1.0, 0, 0, 0], (n, m, 1))
    return sols, lengths


@pytest.mark.parametrize("layout, horizon", [("avoid_everything", 60), ("mpinets", 50)])
def test_both_layouts_convert(tmp_path, layout, horizon):
    sols, lengths = _write(tmp_path / "ref.hdf5", layout, horizon=horizon)
    episodes = read_reference(tmp_path / "ref.hdf5", "cubby/reference", "train")
    assert len(episodes) == 3
    for ep, s, n in zip(episodes, sols, lengths, strict=True):
        np.testing.assert_allclose(ep.trajectory, s[:n])
        assert (ep.cuboids[-1] == 0).all() and (ep.cuboids[0] != 0).any()
        assert ep.cylinders.shape == (2, 9)
    convert_main([str(tmp_path / "ref.hdf5"), "--root", str(tmp_path / "out"), "--repo-id", "local/ref"])
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/ref", root=tmp_path / "out")
    assert ds.num_episodes == 3 and len(ds) == int(lengths.sum())
    item = ds[0]
    assert item["observation.scene.cuboids"].shape == (4, 10)
    from lerobot_avoid_everything.geometry.transforms import pose_to_matrix
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    T = frame_pose(torch.as_tensor(sols[0, lengths[0] - 1])[None])[0]
    torch.testing.assert_close(pose_to_matrix(item["observation.target"].double()), T, atol=1e-5, rtol=0)
    # The reference's goal rule is unknown: the goal is derived as where its expert ended, the last state.
    torch.testing.assert_close(item["observation.goal"].double(), torch.as_tensor(sols[0, lengths[0] - 1]))


def test_unknown_layout_names_the_missing_key(tmp_path):
    with h5py.File(tmp_path / "bad.hdf5", "w") as f:
        f["trajectories"] = np.zeros((2, 10, 7))
    with pytest.raises(KeyError, match="global_solutions"):
        read_reference(tmp_path / "bad.hdf5", "cubby/reference", "train")
    _write(tmp_path / "partial.hdf5", "avoid_everything")
    with h5py.File(tmp_path / "partial.hdf5", "a") as f:
        del f["cylinder_heights"]
    with pytest.raises(KeyError, match="cylinder_heights"):
        read_reference(tmp_path / "partial.hdf5", "cubby/reference", "train")


@pytest.mark.parametrize("module", ["dataset_builders.generate", "dataset_builders.convert_reference"])
def test_cli_help(module):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, check=True)
    assert "--root" in out.stdout
