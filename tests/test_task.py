"""The task's definition: reaching thresholds, the joint-limit clamp, the dataset's own frame rate."""

import json

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.task import dataset_fps, is_reached, pose_errors


def test_reached_is_strictly_inside_both_thresholds():
    pos = np.array([0.0099, 0.0101, 0.005, 0.005])
    ori = np.array([10.0, 10.0, 14.9, 15.1])
    np.testing.assert_array_equal(is_reached(pos, ori), [True, False, True, False])


def test_pose_errors_are_zero_at_the_pose_and_grow_with_a_joint_move():
    from lerobot_avoid_everything.geometry.transforms import matrix_to_pose
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    q = np.asarray(C.NEUTRAL_CONFIG, dtype=np.float64)
    target = matrix_to_pose(frame_pose(torch.as_tensor(q)[None], C.EEF_FRAME))[0].numpy()
    moved = q.copy()
    moved[0] += 0.1  # the base joint swings the gripper sideways by ~0.1 rad × its radius
    pos, ori = pose_errors(np.stack([q, moved]), target)
    assert pos[0] < 1e-9 and ori[0] < 0.05  # arccos near 1 resolves ~0.01° in float64
    assert 0.03 < pos[1] < 0.1 and ori[1] > 1.0


def test_clamp_to_limits_keeps_numpy_and_torch_and_names_a_bad_shape():
    q = np.asarray(C.JOINT_LIMITS_UPPER) + 0.3
    np.testing.assert_array_equal(C.clamp_to_limits(q), C.JOINT_LIMITS_UPPER)
    t = torch.as_tensor(q).requires_grad_(True)
    clamped = C.clamp_to_limits(t - 0.6)  # inside the limits: the gradient passes
    clamped.sum().backward()
    assert torch.equal(t.grad, torch.ones(7, dtype=t.dtype))
    with pytest.raises(ValueError, match=r"\(\.\.\., 7\)"):
        C.clamp_to_limits(np.zeros(6))


def test_dataset_fps_is_read_from_the_dataset(tmp_path):
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"fps": 30}))
    assert dataset_fps(tmp_path) == 30
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"fps": 0}))
    with pytest.raises(ValueError, match="fps"):
        dataset_fps(tmp_path)
    with pytest.raises(FileNotFoundError, match="not a LeRobotDataset"):
        dataset_fps(tmp_path / "elsewhere")
