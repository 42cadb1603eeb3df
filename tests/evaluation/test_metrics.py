import numpy as np
import pytest

from lerobot_avoid_everything.evaluation.metrics import judge_trajectory, summarize
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.kinematics import frame_pose

EMPTY_CYL = np.zeros((16, 9))


def _scene(box_centre) -> np.ndarray:
    cub = np.zeros((40, 10))
    cub[0] = [*box_centre, 1, 0, 0, 0, 0.1, 0.1, 0.1]
    return cub


def _sweep() -> np.ndarray:
    """Neutral pose, joint 1 swept by 1.2 rad over 30 steps: the hand passes (0, ~0.5, ~0.5) on the way."""
    q = np.tile(np.asarray(C.NEUTRAL_CONFIG, dtype=np.float64), (31, 1))
    q[:, 0] += np.linspace(0.0, 1.2, 31)
    return q


def _target_of(q: np.ndarray) -> np.ndarray:
    import torch

    from lerobot_avoid_everything.geometry.transforms import matrix_to_pose

    T = frame_pose(torch.as_tensor(q[None]), C.EEF_FRAME)
    return matrix_to_pose(T)[0].numpy()


def test_a_colliding_trajectory_counts_by_both_checks_and_a_clean_one_by_neither():
    qs = _sweep()
    target = _target_of(qs[-1])
    # A box in the middle of the hand's path (at step 15).
    mid = frame_pose(__import__("torch").as_tensor(qs[15:16]), C.EEF_FRAME)[0, :3, 3].numpy()
    hit = judge_trajectory(_scene(mid), EMPTY_CYL, target, qs, "cubby", "neutral-start")
    assert hit.sphere_collision and hit.mesh_collision
    assert hit.reached and not hit.success and not hit.strict_success  # reached, but through the box
    clean = judge_trajectory(_scene([3.0, 3.0, 3.0]), EMPTY_CYL, target, qs)
    assert not clean.sphere_collision and not clean.mesh_collision
    assert clean.success and clean.strict_success and clean.reached_step == 30
    assert clean.position_error_cm < 1e-3 and clean.collision_agreement == 1.0
    assert clean.path_length_rad == pytest.approx(1.2, rel=1e-6)


def test_success_needs_reaching_within_the_tolerances():
    qs = _sweep()
    far = _target_of(qs[-1])
    far[2] += 0.02  # 2 cm above: the sweep keeps its height, so never reached
    m = judge_trajectory(_scene([3.0, 3.0, 3.0]), EMPTY_CYL, far, qs)
    assert not m.reached and not m.success and m.position_error_cm == pytest.approx(2.0, abs=0.01)
    s = summarize([m, judge_trajectory(_scene([3.0, 3.0, 3.0]), EMPTY_CYL, _target_of(qs[-1]), qs)])
    assert s["n"] == 2 and s["success_pct"] == 50.0 and s["reached_pct"] == 50.0


def test_bad_trajectory_shape_is_named():
    with pytest.raises(ValueError, match="qs"):
        judge_trajectory(_scene([3.0, 3.0, 3.0]), EMPTY_CYL, np.zeros(7), np.zeros((5, 6)))
