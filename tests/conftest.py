"""Test-wide settings: offline Hub, headless MuJoCo, deterministic torch."""

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from lerobot_avoid_everything.robot.constants import JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER  # noqa: E402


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
