import numpy as np
import pytest
import torch

from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.kinematics import forward_kinematics, frame_pose
from lerobot_avoid_everything.robot.points import gripper_points, point_samples, robot_points
from lerobot_avoid_everything.robot.surface_samples import POINTS_PATH, generate

# Per-link counts of the reference 2,048-point sample (FACTS §2).
REFERENCE_COUNTS = {
    "panda_link0": 315,
    "panda_link1": 269,
    "panda_link2": 270,
    "panda_link3": 255,
    "panda_link4": 257,
    "panda_link5": 302,
    "panda_link6": 164,
    "panda_link7": 79,
    "panda_hand": 118,
    "panda_leftfinger": 10,
    "panda_rightfinger": 10,
}


def test_set_sizes_and_links():
    pts, ids = point_samples("robot")
    assert pts.shape == (2048, 3) and ids.shape == (2048,)
    loss_pts, loss_ids = point_samples("loss")
    assert loss_pts.shape == (1024, 3)
    assert C.GEOMETRY_LINKS.index("panda_link0") not in set(loss_ids.tolist())
    g, _ = point_samples("gripper")
    assert g.shape == (128, 3)


def test_per_link_counts_close_to_reference():
    _, ids = point_samples("robot")
    for link, ref in REFERENCE_COUNTS.items():
        n = int((ids == C.GEOMETRY_LINKS.index(link)).sum())
        # The reference sampled other meshes; area shares agree within a factor 1.5 (link6's meshes differ most).
        assert ref / 1.5 <= n <= ref * 1.5, (link, n, ref)


def test_shipped_samples_are_reproducible():
    shipped = np.load(POINTS_PATH)
    fresh = generate(seed=0)
    assert set(shipped.files) == set(fresh)
    for key in fresh:
        np.testing.assert_array_equal(shipped[key], fresh[key], err_msg=key)


def test_robot_points_follow_their_links(random_configs):
    q = torch.as_tensor(random_configs(6))
    moved = robot_points(q)
    assert moved.shape == (6, 2048, 3)
    pts, ids = point_samples("robot")
    T = forward_kinematics(q, C.GEOMETRY_LINKS)
    for k in (0, 500, 1234, 2047):
        Tk = T[:, ids[k]]
        expected = Tk[:, :3, :3] @ torch.as_tensor(pts[k], dtype=torch.float64) + Tk[:, :3, 3]
        torch.testing.assert_close(moved[:, k], expected)


def test_gripper_points_sit_on_the_robot_hand(random_configs):
    """Target points placed at the robot's own right_gripper pose lie on its hand and fingers."""
    q = torch.as_tensor(random_configs(3))
    g = gripper_points(frame_pose(q))
    hand_ids = [C.GEOMETRY_LINKS.index(n) for n in ("panda_hand", "panda_leftfinger", "panda_rightfinger")]
    _, ids = point_samples("robot")
    hand = robot_points(q)[:, np.isin(ids, hand_ids)]
    nearest = torch.cdist(g, hand).amin(dim=-1)
    assert float(nearest.max()) < 0.02  # within the spacing of the two independent samples


def test_robot_points_are_differentiable():
    q = torch.as_tensor(C.NEUTRAL_CONFIG)[None].requires_grad_(True)
    robot_points(q, "loss").sum().backward()
    assert torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0


def test_point_functions_reject_bad_input():
    with pytest.raises(ValueError, match="`q`"):
        robot_points(torch.zeros(2, 6))
    with pytest.raises(ValueError, match="`which`"):
        robot_points(torch.zeros(2, 7), "tool")
    with pytest.raises(ValueError, match="`T_base_rightgripper`"):
        gripper_points(torch.eye(4))
