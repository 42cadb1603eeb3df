"""Constant tensors cached on first use stay usable for training when that first use was under inference mode."""

import torch

from lerobot_avoid_everything.collision import batched
from lerobot_avoid_everything.robot import kinematics, points, spheres
from lerobot_avoid_everything.robot.constants import NEUTRAL_CONFIG


def test_caches_filled_under_inference_mode_do_not_break_autograd():
    for fn in (
        points._homogeneous_by_link,
        points._gripper_tensor,
        kinematics._chain,
        spheres.sphere_tensors,
        batched._scene_sphere_mask,
        batched._pair_tensors,
    ):
        fn.cache_clear()
    q = torch.as_tensor(NEUTRAL_CONFIG, dtype=torch.float32)[None]
    with torch.inference_mode():  # e.g. an evaluation ran first in this process
        points.robot_points(q)
        batched.self_clearance(q)
    q = q.clone().requires_grad_(True)
    (points.robot_points(q).sum() + batched.self_clearance(q).sum()).backward()
    assert q.grad is not None and torch.isfinite(q.grad).all()
