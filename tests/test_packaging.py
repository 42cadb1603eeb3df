import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    return out.stdout.strip()


def test_import_is_cheap_and_needs_no_optional_dependency():
    # LeRobot imports the plugin inside every CLI: it must not pull in MuJoCo, numba, OMPL or the IK solver.
    heavy = ["mujoco", "numba", "ompl", "frankik", "trimesh", "pytorch_kinematics"]
    loaded = _run(
        f"import sys, lerobot_policy_avoid_everything; print(','.join(m for m in {heavy!r} if m in sys.modules))"
    )
    assert loaded == ""


def test_lerobot_discovers_the_distribution():
    out = _run(
        "import sys; from lerobot.utils.import_utils import register_third_party_plugins; "
        "register_third_party_plugins(); print('lerobot_policy_avoid_everything' in sys.modules)"
    )
    assert out == "True"


def test_distribution_metadata():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["name"] == "lerobot_policy_avoid_everything"
    assert meta["requires-python"] == ">=3.12"
    deps = meta["dependencies"]
    assert "lerobot[training]==0.6.1" in deps
    for name in (
        "torch",
        "pytorch-kinematics",
        "mujoco",
        "ompl",
        "fpsample",
        "frankik",
        "safetensors",
        "datasets",
        "huggingface-hub",
        "tqdm",
    ):
        spec = next(d for d in deps if d.split("[")[0].split("<")[0].split(">")[0].split("=")[0] == name)
        assert "<" in spec and ">=" in spec, f"{name} needs a tested range, got {spec!r}"


def test_wheel_carries_the_assets(tmp_path):
    """A built wheel (what users install) holds the description, meshes, samples, spheres and licence."""
    import zipfile

    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("lerobot_policy_avoid_everything-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assets = "lerobot_avoid_everything/robot/assets/"
    for name in ("panda.urdf", "robot_points.npz", "collision_spheres.json", "LICENSE-meshes.txt", "README.md"):
        assert assets + name in names, name
    from lerobot_avoid_everything.robot.description import LINKS

    for link in LINKS:
        if link.collision_mesh:
            assert f"{assets}meshes/collision/{link.collision_mesh}" in names
            assert f"{assets}meshes/{link.visual_mesh}" in names
    assert "lerobot_policy_avoid_everything/__init__.py" in names
    assert "dataset_builders/__init__.py" in names
