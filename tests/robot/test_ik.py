import numpy as np
import pytest
import torch

from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.ik import inverse_kinematics
from lerobot_avoid_everything.robot.kinematics import frame_pose


def test_ik_round_trip(random_configs):
    qs = random_configs(20)
    T = frame_pose(torch.as_tensor(qs)).numpy()
    solutions = inverse_kinematics(T, num_q7_samples=24)
    assert len(solutions) == len(qs)
    found = 0
    for target, sols in zip(T, solutions, strict=True):
        if len(sols) == 0:
            continue
        found += 1
        assert sols.shape[1] == 7
        assert ((sols >= C.JOINT_LIMITS_LOWER) & (sols <= C.JOINT_LIMITS_UPPER)).all()
        back = frame_pose(torch.as_tensor(sols)).numpy()
        np.testing.assert_allclose(back, np.broadcast_to(target, back.shape), atol=1e-6)
    # Every pose came from a valid configuration, so IK must find most of them (q7 is only sampled).
    assert found >= 18


def test_ik_finds_the_original_branch_when_q7_is_sampled_at_it():
    q7_grid = np.linspace(C.JOINT_LIMITS_LOWER[6], C.JOINT_LIMITS_UPPER[6], 8)
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.8, q7_grid[5]])
    T = frame_pose(torch.as_tensor(q)[None]).numpy()
    (sols,) = inverse_kinematics(T, num_q7_samples=8)
    assert np.abs(sols - q).max(axis=1).min() < 1e-6


def test_ik_unreachable_pose_gives_no_solution():
    T = np.eye(4)[None].copy()
    T[0, :3, 3] = [2.0, 0.0, 0.5]  # 2 m away: out of reach
    (sols,) = inverse_kinematics(T)
    assert sols.shape == (0, 7)


def test_ik_rejects_bad_input():
    with pytest.raises(ValueError, match="T_base_rightgripper"):
        inverse_kinematics(np.eye(4))
    bad = np.eye(4)[None] * 2
    bad[0, 3, 3] = 1
    with pytest.raises(ValueError, match="T_base_rightgripper"):
        inverse_kinematics(bad)
    nan = np.eye(4)[None].copy()
    nan[0, 0, 3] = np.nan
    with pytest.raises(ValueError, match="T_base_rightgripper"):
        inverse_kinematics(nan)
