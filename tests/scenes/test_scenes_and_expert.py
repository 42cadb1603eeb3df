import numpy as np
import pytest
import torch

from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
from lerobot_avoid_everything.expert import ExpertConfig, solve
from lerobot_avoid_everything.geometry.transforms import pose_to_matrix
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.kinematics import frame_pose
from lerobot_avoid_everything.scenes import FAMILIES, MAX_PRIMITIVES, sample_scene_and_problems


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_scenes_are_reproducible_and_valid(family):
    a_scene, a_problems = sample_scene_and_problems(family, np.random.default_rng([3, 1]), 3)
    b_scene, b_problems = sample_scene_and_problems(family, np.random.default_rng([3, 1]), 3)
    for x, y in zip(a_scene.arrays(), b_scene.arrays(), strict=True):
        np.testing.assert_array_equal(x, y)
    assert [p.problem_type for p in a_problems] == [p.problem_type for p in b_problems]
    assert a_scene.num_primitives < MAX_PRIMITIVES
    checker = PlannerCollisionChecker(*a_scene.arrays(), margin=0.005)
    assert checker.is_valid(C.NEUTRAL_CONFIG)
    for p in a_problems:
        assert checker.is_valid(p.start)
        assert checker.valid_batch(p.goals).all()  # targets reached by collision-free IK, 5 mm clear
        T_goal = frame_pose(torch.as_tensor(p.goals)).numpy()
        np.testing.assert_allclose(
            T_goal,
            np.broadcast_to(pose_to_matrix(torch.as_tensor(p.target_pose, dtype=torch.float64)).numpy(), T_goal.shape),
            atol=1e-5,
        )


def test_expert_trajectory_respects_limits_and_scene():
    rng = np.random.default_rng(5)
    scene, problems = sample_scene_and_problems("tabletop", rng, 4)
    checker = PlannerCollisionChecker(*scene.arrays(), margin=0.005)
    cfg = ExpertConfig(time_limit=0.3)
    solved = 0
    dt = 1.0 / cfg.fps
    for p in problems:
        r = solve(checker, p.start, p.goals, cfg, rng)
        assert r.reason == "ok" or not r.success
        if not r.success:
            continue
        solved += 1
        traj = r.trajectory
        assert 2 <= len(traj) <= cfg.max_steps
        np.testing.assert_allclose(traj[0], p.start, atol=1e-6)
        assert np.abs(p.goals - traj[-1]).max(axis=1).min() < 1e-6
        assert (np.abs(np.diff(traj, axis=0)) <= C.VELOCITY_LIMITS * dt * (1 + 1e-6)).all()
        acc = np.diff(traj, 2, axis=0) / dt**2
        assert (np.abs(acc) <= C.ACCELERATION_LIMITS).all()
        assert checker.valid_batch(traj).all()
        assert all(checker.motion_valid(traj[k], traj[k + 1], 0.01) for k in range(len(traj) - 1))
    assert solved >= 2


def test_expert_reports_failures_with_a_reason():
    from lerobot_avoid_everything.geometry import Cuboid, pack_scene

    checker = PlannerCollisionChecker(*pack_scene([Cuboid((0.0, 0.0, 0.5), (2.0, 2.0, 2.0))], []), margin=0.005)
    r = solve(checker, C.NEUTRAL_CONFIG, C.NEUTRAL_CONFIG[None], ExpertConfig(time_limit=0.1), np.random.default_rng(0))
    assert not r.success and r.reason == "start_in_collision" and r.trajectory is None
    with pytest.raises(ValueError, match="planner"):
        ExpertConfig(planner="ait*")


def test_trajectory_timing_sets_which_ends_are_at_rest():
    """`rest` starts and ends with steps inside the policy's input noise, `cruise` with full-speed steps,
    `cruise_stop` leaves at speed and arrives at rest; all within the velocity limits."""
    from lerobot_avoid_everything.expert.trajectory import time_parameterize
    from lerobot_avoid_everything.robot import constants as C

    class Free:
        def valid_batch(self, qs):
            return np.ones(len(qs), dtype=bool)

        def motion_valid(self, a, b, resolution):
            return True

    path = np.array([C.NEUTRAL_CONFIG, C.NEUTRAL_CONFIG + 0.6, C.NEUTRAL_CONFIG + np.array([1.2, 0.6, 0, 0, 0, 0, 0])])
    v_step = C.VELOCITY_LIMITS / 18
    steps = {}
    for timing in ("rest", "cruise", "cruise_stop"):
        traj, reason = time_parameterize(
            path, 1 / 18, C.VELOCITY_LIMITS, C.ACCELERATION_LIMITS, Free(), 60, 0.01, timing=timing
        )
        assert reason == "ok"
        d = np.abs(np.diff(traj, axis=0))
        assert (d <= v_step * 1.001).all()  # within the velocity limits at every step
        steps[timing] = d.max(axis=1)
    assert steps["rest"][0] < 0.03 and steps["rest"][-1] < 0.03
    assert steps["cruise"][0] > 0.06 and steps["cruise"][-1] > 0.06
    assert steps["cruise_stop"][0] > 0.06 and steps["cruise_stop"][-1] < 0.03
