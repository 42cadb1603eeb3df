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


class _PerStateChecker:
    """The checker without its edge test: the planner falls back to OMPL's validator, one callback per state."""

    def __init__(self, checker):
        self._checker = checker

    def __getattr__(self, name):
        if name == "edge_checks":
            raise AttributeError(name)
        return getattr(self._checker, name)


@pytest.mark.parametrize("planner", ["bitstar", "rrtconnect"])
def test_edge_validator_plans_what_per_state_callbacks_plan(planner):
    """One call per edge must change nothing a user sees: the same paths, stopped by the same check budget."""
    from lerobot_avoid_everything.expert.planner import plan_path

    scene, problems = sample_scene_and_problems("cubby", np.random.default_rng(3), 3)
    checker = PlannerCollisionChecker(*scene.arrays(), margin=0.005)
    # The check budget, not the time cap, must end planning for plans to be reproducible.
    cfg = ExpertConfig(planner=planner, time_limit=30.0, seed=7)
    planned = 0
    for p in problems:
        per_state = plan_path(_PerStateChecker(checker), p.start, p.goals, cfg)
        per_edge = plan_path(checker, p.start, p.goals, cfg)
        assert per_state[1] == per_edge[1]
        if per_state[0] is not None:
            planned += 1
            np.testing.assert_array_equal(per_state[0], per_edge[0])
    assert planned >= 1


def test_edge_checks_visit_states_in_ompl_order():
    """End state first, then breadth-first bisection; the count is the states checked up to the first collision."""
    rng = np.random.default_rng(0)
    scene, _ = sample_scene_and_problems("cubby", rng, 1)
    checker = PlannerCollisionChecker(*scene.arrays(), margin=0.005)
    lo, hi = C.joint_range(0.95)
    collided = 0
    for _ in range(200):
        q0, q1 = rng.uniform(lo, hi), rng.uniform(lo, hi)
        n = int(rng.integers(1, 60))
        order = [n]
        ranges = [(1, n - 1)] if n >= 2 else []
        while ranges:
            a, b = ranges.pop(0)
            mid = (a + b) // 2
            order.append(mid)
            ranges += [r for r in ((a, mid - 1), (mid + 1, b)) if r[0] <= r[1]]
        expected = (True, len(order))
        for k, step in enumerate(order):
            if not checker.is_valid(q0 + (q1 - q0) * (step / n)):
                expected = (False, k + 1)
                break
        collided += not expected[0]
        assert checker.edge_checks(q0, q1, n) == expected
    assert 20 <= collided <= 180


def _reference_shortcut(path, checker, iterations, resolution, rng):
    """The straightforward loop the compiled shortcut replaced (NumPy's `choice`, a list of states)."""
    from lerobot_avoid_everything.expert.trajectory import path_length

    pts = [p.copy() for p in path]
    for _ in range(iterations):
        if len(pts) < 3:
            break
        i, j = sorted(rng.choice(len(pts) - 1, 2, replace=False))
        a = pts[i] + rng.uniform() * (pts[i + 1] - pts[i])
        b = pts[j] + rng.uniform() * (pts[j + 1] - pts[j])
        old = path_length(np.array([a, *pts[i + 1 : j + 1], b]))
        if np.linalg.norm(b - a) < old - 1e-9 and checker.motion_valid(a, b, resolution):
            pts = [*pts[: i + 1], a, b, *pts[j + 1 :]]
    out = [pts[0]]
    for p in pts[1:]:
        if np.linalg.norm(p - out[-1]) > 1e-6:
            out.append(p)
    return np.array(out)


def test_shortcut_makes_the_reference_loops_paths():
    """The same seed, the same shortcut path, bit for bit, and the generator left in the same state: the
    expert's trajectories do not change with the compiled shortcut."""
    from lerobot_avoid_everything.expert.planner import plan_path
    from lerobot_avoid_everything.expert.trajectory import shortcut

    cfg = ExpertConfig()
    compared = 0
    for family in ("cubby", "tabletop"):
        scene, problems = sample_scene_and_problems(family, np.random.default_rng(4), 3)
        checker = PlannerCollisionChecker(*scene.arrays(), margin=cfg.margin)
        for k, p in enumerate(problems):
            path = plan_path(checker, p.start, p.goals, cfg)[0]
            if path is None:
                continue
            # A short path too: three states, where the loop stops once the two segments are one.
            for start in (path, path[:3]):
                fast, slow = np.random.default_rng(k), np.random.default_rng(k)
                ours = shortcut(start, checker, cfg.shortcut_iterations, cfg.edge_resolution, fast)
                reference = _reference_shortcut(start, checker, cfg.shortcut_iterations, cfg.edge_resolution, slow)
                np.testing.assert_array_equal(ours, reference)
                assert fast.bit_generator.state == slow.bit_generator.state
                compared += 1
    assert compared >= 4
