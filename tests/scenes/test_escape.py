"""The expert from a start inside its margin: DAgger's states before a collision lie within the conservative
expert's 2 cm of an obstacle, and the expert must plan from them rather than refuse (appendix H)."""

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
from lerobot_avoid_everything.collision.tight_grasps import penetrating, tight_grasp_set
from lerobot_avoid_everything.expert import ExpertConfig, solve
from lerobot_avoid_everything.expert.escape import clearance
from lerobot_avoid_everything.finetune.dagger import EXPERTS
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.kinematics import frame_pose
from lerobot_avoid_everything.scenes.base import valid_ik

CONSERVATIVE = EXPERTS["conservative"]
# The check budget decides, not the time cap, so the plan is the same on a loaded machine.
CFG = ExpertConfig(margin=CONSERVATIVE, time_limit=30.0)


@pytest.fixture(scope="module")
def shelf_case():
    """A side grasp in a shelf compartment, its meshes 13 mm and its spheres about 1 cm from a wall, and the
    neutral pose's gripper pose (outside the shelf) as the target."""
    (case,) = tight_grasp_set(1, seed=0, kinds=("shelf",), gaps=(0.013, 0.013))
    checker = PlannerCollisionChecker(case.cuboids, case.cylinders, margin=CONSERVATIVE)
    T_target = frame_pose(torch.as_tensor(C.NEUTRAL_CONFIG, dtype=torch.float64)[None])[0].numpy()
    return case, checker, valid_ik(T_target, checker)


def test_conservative_expert_plans_out_of_its_margin_from_1cm_off_a_shelf(shelf_case):
    case, checker, goals = shelf_case
    c_start = clearance(case.q, case.cuboids, case.cylinders)[0]
    assert 0.007 < c_start < 0.012 and not checker.is_valid(case.q) and len(goals)

    r = solve(checker, case.q, goals, CFG, np.random.default_rng(0))

    assert r.success, r.reason
    assert r.escaped
    traj = r.trajectory
    np.testing.assert_array_equal(traj[0], case.q)
    c = clearance(traj, case.cuboids, case.cylinders)
    assert c.min() >= c_start - 1e-5  # never nearer the scene than the start
    out = int(np.argmax(c >= CONSERVATIVE))
    assert 0 < out <= 3  # out of the margin within the first waypoints ...
    assert (c[out:] >= CONSERVATIVE).all()  # ... and kept from there on, segments included
    assert all(checker.motion_valid(traj[k], traj[k + 1], CFG.edge_resolution) for k in range(out, len(traj) - 1))
    # The same state with the escape switched off is refused, as before.
    refused = solve(
        checker, case.q, goals, ExpertConfig(margin=CONSERVATIVE, escape_start=False), np.random.default_rng(0)
    )
    assert refused.reason == "start_in_collision"


def test_a_start_in_contact_is_still_refused(shelf_case):
    case, checker, goals = shelf_case
    q_in_wall, _ = penetrating(case, 0.002)
    assert not checker.with_margin(0.0).is_valid(q_in_wall)
    r = solve(checker, q_in_wall, goals, CFG, np.random.default_rng(0))
    assert not r.success and r.reason == "start_in_collision" and not r.escaped


def test_conservative_expert_reaches_a_goal_1cm_off_a_shelf_from_outside_its_margin(shelf_case):
    """The mirror case: every solution of the target lies inside the 2 cm margin (a tight shelf grasp). The
    expert keeps its margin up to the last waypoints and enters it only on the way in, never nearer the scene
    than the goal."""
    case, checker, _ = shelf_case
    c_goal = clearance(case.q, case.cuboids, case.cylinders)[0]
    start = C.NEUTRAL_CONFIG
    assert checker.is_valid(start) and not checker.is_valid(case.q)

    r = solve(checker, start, case.q[None], CFG, np.random.default_rng(0))

    assert r.success, r.reason
    assert r.approached and not r.escaped
    traj = r.trajectory
    np.testing.assert_allclose(traj[-1], case.q, atol=1e-6)
    c = clearance(traj, case.cuboids, case.cylinders)
    assert c.min() >= c_goal - 1e-5  # never nearer the scene than the goal
    last = len(c) - 1 - int(np.argmax(c[::-1] >= CONSERVATIVE))
    assert len(c) - 4 <= last < len(c) - 1  # the margin is entered only within the last waypoints ...
    assert (c[: last + 1] >= CONSERVATIVE).all()  # ... and kept until then, segments included
    assert all(checker.motion_valid(traj[k], traj[k + 1], CFG.edge_resolution) for k in range(last))
    # With the escapes switched off there is no goal to plan to.
    refused = solve(
        checker, start, case.q[None], ExpertConfig(margin=CONSERVATIVE, escape_start=False), np.random.default_rng(0)
    )
    assert not refused.success and refused.reason == "goal_inside_margin"
