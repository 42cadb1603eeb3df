"""Test-wide settings: offline Hub, headless MuJoCo, deterministic torch."""

import contextlib
import json
import os
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from lerobot_avoid_everything.data.generation import GenerationConfig, build  # noqa: E402
from lerobot_avoid_everything.robot.constants import JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture
def random_configs(rng: np.random.Generator):
    """`random_configs(n)`: n configurations uniform inside the joint limits, float64 numpy."""
    return lambda n: rng.uniform(JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER, (n, 7))


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def tiny_overrides() -> dict:
    """The smallest network that exercises every piece (3 SA layers, a transformer layer)."""
    return json.loads((ROOT / "configs" / "policy_tiny.json").read_text())


def _scene_policy(dataset_meta=None, cloud_points: int | None = None, **overrides):
    """An `AvoidEverythingPolicy` on the CPU with the data contract's features: the scene primitives, or with
    `cloud_points` an obstacle cloud of that many points instead."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
    from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

    inputs = {"observation.state": (7,), "observation.target": (7,), "observation.goal": (7,)}
    if cloud_points is None:
        inputs |= {"observation.scene.cuboids": (40, 10), "observation.scene.cylinders": (16, 9)}
    features = {k: PolicyFeature(FeatureType.STATE, s) for k, s in inputs.items()}
    if cloud_points is not None:
        features["observation.environment_state"] = PolicyFeature(FeatureType.ENV, (cloud_points, 3))
    sa = overrides.pop("sa_widths", None)
    cfg = AvoidEverythingConfig(
        input_features=features,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))},
        device="cpu",
        **overrides,
    )
    if sa is not None:
        cfg.sa_widths = tuple(tuple(w) for w in sa)
    return AvoidEverythingPolicy(cfg, dataset_meta=dataset_meta)


@pytest.fixture(scope="session")
def scene_policy():
    """`scene_policy(dataset_meta=None, cloud_points=None, **config_overrides)`: a policy on the contract's
    features (`_scene_policy`)."""
    return _scene_policy


@pytest.fixture(scope="session")
def cubby_dataset(tmp_path_factory):
    """A small cubby dataset made by the builder: (root, repo_id)."""
    root = tmp_path_factory.mktemp("policy_data") / "cubby"
    cfg = GenerationConfig(family="cubby", num_scenes=2, problems_per_scene=3, seed=1, expert={"time_limit": 0.1})
    build(cfg, root, "local/policy_cubby", progress=False)
    return root, "local/policy_cubby"


def _offline_env() -> dict:
    return {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "MUJOCO_GL": "egl"}


def run_killable(cmd: list[str], env=None, cwd=None, timeout: float = 900):
    """`subprocess.run(cmd)` in a session of its own, whose whole process group (torchrun's workers, DataLoader
    workers, Ray) is killed when `timeout` passes: `subprocess.run` kills only the child and then waits for pipes
    that a hung grandchild still holds open. Raises `subprocess.TimeoutExpired` after the kill."""
    import signal
    import subprocess

    proc = subprocess.Popen(
        cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise subprocess.TimeoutExpired(cmd, timeout, out, err) from None
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # nothing of it outlives the test
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _lerobot_cli(name: str, args: list[str], cwd=None, timeout: int = 900):
    """Run one of LeRobot's console scripts of this environment, offline."""
    import sys

    exe = Path(sys.executable).with_name(name)
    return run_killable([str(exe), *args], env=_offline_env(), cwd=cwd, timeout=timeout)


def _run_module(module: str, args: list[str], cwd=None, timeout: int = 900):
    """`python -m module args...` in this environment, offline."""
    import sys

    return run_killable([sys.executable, "-m", module, *args], env=_offline_env(), cwd=cwd, timeout=timeout)


@pytest.fixture(scope="session")
def run_module():
    """`run_module(module, args, cwd=None)`: run `python -m module` offline; returns the CompletedProcess."""
    return _run_module


@pytest.fixture(scope="session")
def lerobot_cli():
    """`lerobot_cli(name, args)`: run a LeRobot console script (lerobot-train, lerobot-eval) offline."""
    return _lerobot_cli


def _tiny_train_args(dataset, tiny_overrides: dict) -> list[str]:
    """lerobot-train's arguments for the tiny policy on `dataset`, offline, on the CPU, saving every 2 steps."""
    root, repo_id = dataset
    return [
        "--policy.type=avoid_everything",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        "--batch_size=4",
        "--num_workers=0",
        "--save_freq=2",
        "--wandb.enable=false",
        *(f"--policy.{k}={json.dumps(v).replace(' ', '')}" for k, v in tiny_overrides.items()),
    ]


@pytest.fixture(scope="session")
def tiny_train_args(cubby_dataset, tiny_overrides) -> list[str]:
    """`_tiny_train_args` on the cubby dataset (add `--steps` and `--output_dir`)."""
    return _tiny_train_args(cubby_dataset, tiny_overrides)


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_train_args, tmp_path_factory):
    """`pretrained_model` folder of a tiny policy trained by lerobot-train for two steps."""
    out = tmp_path_factory.mktemp("tiny_run") / "run"
    r = _lerobot_cli("lerobot-train", [*tiny_train_args, "--steps=2", f"--output_dir={out}"])
    assert r.returncode == 0, r.stderr[-3000:]
    return out / "checkpoints" / "last" / "pretrained_model"


@pytest.fixture(scope="session")
def killable():
    """`killable(cmd, env=None, cwd=None, timeout=900)`: `run_killable`, the process group killed on timeout."""
    return run_killable
