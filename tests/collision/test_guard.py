"""The run-time guard against the project's own checker: what it returns is clear, what was clear is untouched,
and it knows only what it is shown."""

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker, sphere_centers_numpy
from lerobot_avoid_everything.collision.guard import (
    CLEAR,
    CLOUD_MARGIN_M,
    HELD,
    PROJECTION_STEP_FACTOR,
    SCENE_MARGIN_M,
    STATUSES,
    clearances,
    guard,
    observed_obstacles,
)
from lerobot_avoid_everything.geometry.sampling import sample_scene_surface
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.constants import GEOMETRY_LINKS, SCENE_COLLISION_LINKS
from lerobot_avoid_everything.robot.spheres import sphere_model
from lerobot_avoid_everything.sim.env import sample_problem

LO, HI = np.asarray(C.JOINT_LIMITS_LOWER), np.asarray(C.JOINT_LIMITS_UPPER)


def _cloud(cuboids, cylinders, n=4096, seed=0):
    cub = torch.as_tensor(cuboids, dtype=torch.float64)[None]
    cyl = torch.as_tensor(cylinders, dtype=torch.float64)[None]
    return sample_scene_surface(cub, cyl, n, torch.Generator().manual_seed(seed))[0].numpy()


def _near_obstacle_states(problem, obstacles, checker, rng, n):
    """Collision-free configurations within 3 cm of the observed obstacles, and a policy-sized step from each."""
    out = []
    while len(out) < n:
        q = np.clip(problem.start + rng.normal(0, 0.5, 7), LO, HI)
        scene, own = clearances(q, obstacles, 0.05)
        if 0.0 <= scene < 0.03 and own >= 0.0 and checker.is_valid(q):
            out.append((q, np.clip(q + rng.normal(0, 0.06, 7), LO, HI)))
    return out


@pytest.mark.parametrize("family", ["cubby", "tabletop", "merged_cubby", "dresser"])
def test_what_the_guard_returns_is_clear_or_the_current_configuration(family):
    """On random scenes, from configurations near the obstacles with steps into them: the command and the motion
    to it pass the planner's checker (sphere model, self-collision, 0.01 rad edges), or the arm is held; no joint
    moves farther than `PROJECTION_STEP_FACTOR` times the action's largest joint move."""
    rng = np.random.default_rng(["cubby", "tabletop", "merged_cubby", "dresser"].index(family))
    changed = 0
    for _ in range(3):
        problem = sample_problem(family, rng)
        checker = PlannerCollisionChecker(problem.cuboids, problem.cylinders)
        obstacles = observed_obstacles(problem.cuboids, problem.cylinders)
        for q, action in _near_obstacle_states(problem, obstacles, checker, rng, 40):
            r = guard(q, action, obstacles)
            assert r.status in STATUSES
            if r.status == HELD:
                assert np.array_equal(r.q, q) and r.reason
                continue
            assert ((r.q >= LO) & (r.q <= HI)).all()
            assert np.abs(r.q - q).max() <= PROJECTION_STEP_FACTOR * np.abs(action - q).max() + 1e-12, (r, q, action)
            assert checker.is_valid(r.q), (r, q, action)
            assert checker.motion_valid(q, r.q, 0.01), (r, q, action)
            assert clearances(r.q, obstacles)[0] >= min(SCENE_MARGIN_M, clearances(q, obstacles)[0]) - 1e-9
            changed += r.status != CLEAR
    assert changed > 20  # the steps went into the obstacles often enough for the test to mean something


def test_a_clear_action_comes_back_unchanged():
    rng = np.random.default_rng(7)
    problem = sample_problem("tabletop", rng)
    obstacles = observed_obstacles(problem.cuboids, problem.cylinders)
    checker = PlannerCollisionChecker(problem.cuboids, problem.cylinders, margin=SCENE_MARGIN_M)
    passed = 0
    for _ in range(200):
        q = np.clip(problem.start + rng.normal(0, 0.3, 7), LO, HI)
        action = np.clip(q + rng.normal(0, 0.03, 7), LO, HI)
        if not (checker.is_valid(q) and checker.motion_valid(q, action, 0.005)):
            continue
        r = guard(q, action, obstacles)
        assert r.status == CLEAR and r.q is action and r.reason == ""
        passed += 1
    assert passed > 50


def test_from_a_cloud_an_obstacle_it_does_not_show_is_unknown_to_the_guard():
    """The guard reads the cloud alone: a box the cloud does not show is walked into (the true scene behind the
    camera decides nothing); the same box in the cloud is avoided."""
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    floor = np.array([[0.0, 0.0, -0.00225, 1, 0, 0, 0, 2.0, 2.0, 0.0045]])
    q = np.asarray(C.NEUTRAL_CONFIG, dtype=np.float64)
    action = q.copy()
    action[1] += 0.25  # the arm leans forward, its hand 15 cm further
    hand = frame_pose(torch.as_tensor(action)[None])[0, :3, 3].numpy()
    box = np.array([[*hand, 1, 0, 0, 0, 0.06, 0.06, 0.06]])  # where the hand goes
    no_cylinders = np.zeros((0, 9))
    assert not PlannerCollisionChecker(np.concatenate([floor, box]), no_cylinders).is_valid(action)
    shown = _cloud(floor, no_cylinders)
    r = guard(q, action, observed_obstacles(cloud=shown))
    assert r.status == CLEAR and r.q is action
    with_box = observed_obstacles(cloud=np.concatenate([shown, _cloud(box, no_cylinders, 1024)]))
    assert clearances(q, with_box)[0] >= CLOUD_MARGIN_M  # the arm starts clear of it
    r_box = guard(q, action, with_box)
    assert r_box.status != CLEAR
    assert clearances(r_box.q, with_box)[0] >= CLOUD_MARGIN_M - 1e-9


def test_boxed_in_the_guard_holds_and_says_why():
    """A cloud that wraps every sphere of the arm a little inside the guard's margin: no step is clear."""
    q = np.asarray(C.NEUTRAL_CONFIG, dtype=np.float64)
    m = sphere_model().scene
    keep = np.isin(m.link_ids, [GEOMETRY_LINKS.index(n) for n in SCENE_COLLISION_LINKS])
    centres, radii = sphere_centers_numpy(q, "scene")[keep], m.radii[keep]
    rng = np.random.default_rng(0)
    shell = CLOUD_MARGIN_M - 0.002
    d = rng.normal(size=(len(radii), 60, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    points = (centres[:, None] + d * (radii[:, None, None] + shell)).reshape(-1, 3)
    gaps = np.linalg.norm(points[:, None] - centres[None], axis=-1) - radii[None]
    cage = observed_obstacles(cloud=points[gaps.min(axis=1) >= shell - 1e-9])
    for action in (q + 0.1, q - 0.05, q + rng.normal(0, 0.1, 7)):
        r = guard(q, np.clip(action, LO, HI), cage)
        assert r.status == HELD and np.array_equal(r.q, q)
        assert "no clear configuration" in r.reason
    cage_hit = observed_obstacles(cloud=centres[-1:])  # a point inside a sphere: the arm is already in collision
    r = guard(q, q + 0.01, cage_hit)
    assert r.status == HELD and "current configuration is in collision" in r.reason


def test_bad_input_is_named():
    problem = sample_problem("cubby", np.random.default_rng(0))
    obstacles = observed_obstacles(problem.cuboids, problem.cylinders)
    q = np.asarray(C.NEUTRAL_CONFIG)
    with pytest.raises(ValueError, match="action"):
        guard(q, q[:6], obstacles)
    with pytest.raises(ValueError, match="finite"):
        guard(q, np.full(7, np.nan), obstacles)
    with pytest.raises(ValueError, match="points"):
        observed_obstacles(cloud=np.zeros((5, 4)))
    with pytest.raises(ValueError, match="cuboids"):
        observed_obstacles(np.zeros((3, 9)), problem.cylinders)
