import math

import frankik
import mujoco
import numpy as np
import pytest
import torch

from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.description import URDF_PATH, urdf_text
from lerobot_avoid_everything.robot.kinematics import forward_kinematics, frame_pose
from lerobot_avoid_everything.robot.mujoco_model import panda_spec

BODIES = (*C.GEOMETRY_LINKS, "panda_link8")
SITES = (C.EEF_FRAME, C.GRASPTARGET_FRAME)


@pytest.fixture(scope="module")
def mj():
    model = panda_spec(visual=False).compile()
    return model, mujoco.MjData(model)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fk_matches_mujoco(mj, random_configs, dtype):
    model, data = mj
    qs = random_configs(200)
    T = forward_kinematics(torch.as_tensor(qs, dtype=dtype), BODIES + SITES)
    assert T.dtype == dtype and T.shape == (200, len(BODIES) + len(SITES), 4, 4)
    T = T.double().numpy()
    worst_pos, worst_rot = 0.0, 0.0
    for k, q in enumerate(qs):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        ref = [(data.xpos[model.body(n).id], data.xmat[model.body(n).id]) for n in BODIES]
        ref += [(data.site_xpos[model.site(n).id], data.site_xmat[model.site(n).id]) for n in SITES]
        for i, (pos, mat) in enumerate(ref):
            worst_pos = max(worst_pos, np.abs(T[k, i, :3, 3] - pos).max())
            worst_rot = max(worst_rot, np.abs(T[k, i, :3, :3] - mat.reshape(3, 3)).max())
    assert worst_pos <= 1e-5
    assert worst_rot <= 1e-5


def test_fk_matches_published_kinematics(random_configs):
    """frankik implements Franka's published DH kinematics; its EE is link8 · Rz(-π/4) · Tz(0.1034)."""
    qs = random_configs(100)
    T_link8 = frame_pose(torch.as_tensor(qs), "panda_link8").numpy()
    offset = np.eye(4)
    offset[:3, :3] = [
        [math.cos(-math.pi / 4), -math.sin(-math.pi / 4), 0],
        [math.sin(-math.pi / 4), math.cos(-math.pi / 4), 0],
        [0, 0, 1],
    ]
    offset[2, 3] = 0.1034
    for q, T in zip(qs, T_link8, strict=True):
        np.testing.assert_allclose(T @ offset, frankik.fk(q), atol=1e-7)  # pk parses rpy in float32


def test_right_gripper_definition(random_configs):
    """FACTS §1: right_gripper = link8 · Tz(0.10) · Rz(3π/4)."""
    q = torch.as_tensor(random_configs(10))
    T8, Trg = forward_kinematics(q, ("panda_link8", C.EEF_FRAME)).unbind(1)
    c, s = math.cos(3 * math.pi / 4), math.sin(3 * math.pi / 4)
    X = torch.tensor([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0.10], [0, 0, 0, 1]], dtype=torch.float64)
    torch.testing.assert_close(T8 @ X, Trg, atol=1e-7, rtol=0)  # pk parses rpy in float32


def test_fk_gradient_matches_finite_differences(random_configs):
    q = torch.as_tensor(random_configs(4), dtype=torch.float64).requires_grad_(True)
    pos = frame_pose(q)[:, :3, 3].sum()
    (grad,) = torch.autograd.grad(pos, q)
    eps = 1e-6
    fd = torch.zeros_like(q)
    with torch.no_grad():
        for j in range(7):
            dq = torch.zeros_like(q)
            dq[:, j] = eps
            fd[:, j] = (frame_pose(q + dq)[:, :3, 3].sum(-1) - frame_pose(q - dq)[:, :3, 3].sum(-1)) / (2 * eps)
    torch.testing.assert_close(grad, fd, atol=1e-6, rtol=1e-5)


def test_shipped_urdf_is_the_description():
    assert URDF_PATH.read_text() == urdf_text()


def test_normalization_round_trip_and_limits():
    lo = torch.as_tensor(C.JOINT_LIMITS_LOWER)[None]
    hi = torch.as_tensor(C.JOINT_LIMITS_UPPER)[None]
    torch.testing.assert_close(C.normalize_joints(lo), -torch.ones(1, 7, dtype=torch.float64))
    torch.testing.assert_close(C.normalize_joints(hi), torch.ones(1, 7, dtype=torch.float64))
    q = torch.rand(5, 7, dtype=torch.float64) * (hi - lo) + lo
    torch.testing.assert_close(C.unnormalize_joints(C.normalize_joints(q)), q)
    assert bool(C.within_limits(torch.as_tensor(C.NEUTRAL_CONFIG)[None]).all())
    assert not bool(C.within_limits(hi + 0.01).any())


@pytest.mark.parametrize(
    "q, match",
    [
        (torch.zeros(7), "shape"),
        (torch.zeros(3, 6), "shape"),
        (torch.zeros(3, 7, dtype=torch.int64), "floating"),
        (torch.tensor([[0.0, 0, 0, -1.0, 0, 1.0, float("nan")]]), "non-finite"),
        (np.zeros((1, 7)), "torch.Tensor"),
    ],
)
def test_fk_rejects_bad_q(q, match):
    with pytest.raises(ValueError, match=rf"`q`.*{match}|{match}.*`q`|`q`"):
        forward_kinematics(q)
    with pytest.raises(ValueError, match="`q`"):
        forward_kinematics(q)


def test_fk_rejects_unknown_frame():
    with pytest.raises(ValueError, match="frames.*panda_link42"):
        forward_kinematics(torch.zeros(1, 7), ("panda_link42",))
