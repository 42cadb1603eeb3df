import numpy as np
import pytest
import torch

from lerobot_avoid_everything.collision.batched import (
    scene_clearance,
    scene_collision,
    self_clearance,
    self_collision,
    sphere_clearances,
)
from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker, sphere_centers_numpy
from lerobot_avoid_everything.collision.mujoco_validation import random_clutter, validate
from lerobot_avoid_everything.geometry import Cuboid, pack_scene
from lerobot_avoid_everything.geometry.sdf import scene_sdf
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.kinematics import frame_pose
from lerobot_avoid_everything.robot.spheres import sphere_centers, sphere_tensors


def _batched(cub, cyl, n):
    return (
        torch.as_tensor(cub, dtype=torch.float64)[None].expand(n, -1, -1),
        torch.as_tensor(cyl, dtype=torch.float64)[None].expand(n, -1, -1),
    )


def test_fast_kinematics_match_torch(random_configs):
    for q in random_configs(20):
        np.testing.assert_allclose(
            sphere_centers_numpy(q), sphere_centers(torch.as_tensor(q)[None])[0].numpy(), atol=1e-7
        )


def test_torch_clearances_exact_near_the_scene_and_lower_bounds_beyond(rng, random_configs):
    """The clustered torch path against every sphere measured: equal below `EXACT_BELOW`; beyond it a lower
    bound that is itself at least `EXACT_BELOW`; gradients where they are exact."""
    from lerobot_avoid_everything.collision.batched import EXACT_BELOW

    cub, cyl = random_clutter(rng, 12, 6)
    q = torch.as_tensor(random_configs(200))
    cubt, cylt = _batched(cub, cyl, len(q))
    _, radii, link_ids = sphere_tensors("cpu", torch.float64, "scene")
    brute = scene_sdf(sphere_centers(q), cubt, cylt) - radii
    clustered = sphere_clearances(q, cubt, cylt)
    scene_links = link_ids > 0
    near = brute[:, scene_links] < EXACT_BELOW
    assert 0.01 < near.float().mean() < 0.9
    torch.testing.assert_close(clustered[:, scene_links][near], brute[:, scene_links][near])
    far = clustered[:, scene_links][~near]
    assert (far >= EXACT_BELOW).all() and (far <= brute[:, scene_links][~near] + 1e-12).all()
    x = q.clone().requires_grad_(True)
    torch.relu(0.01 - sphere_clearances(x, cubt, cylt)).sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_broad_phase_lists_every_primitive_a_link_bound_can_reach(rng):
    """The planner checker's grid (`_build_grid`) is conservative: from any point, a bounding sphere of the
    largest link radius that passes the scene test's sphere and box tests against a primitive finds it in the
    point's list, so the verdicts are those of testing every primitive. Points on cell corners, a slab that
    spans many cells, and boxes that straddle or lie beyond the grid's edge (whose points get every primitive)."""
    from lerobot_avoid_everything.collision.fast import (
        _GRID_CELL,
        _GRID_DIMS,
        _GRID_LOW,
        _build_grid,
        _grid_cell,
        pack_primitives,
    )

    cub, cyl = random_clutter(rng, 12, 6)
    tilted = (np.cos(0.3), np.sin(0.3), 0.0, 0.0)
    extra, _ = pack_scene(
        [Cuboid([0.6, 0.0, 0.4], [0.02, 1.6, 0.8], tilted), Cuboid([1.2, 1.2, 1.6], [0.3, 0.3, 0.3])], []
    )
    prims, kind = pack_primitives(np.concatenate([cub, extra]), cyl)
    reach = 0.2 + 0.005
    grid = np.array([*_GRID_LOW, _GRID_CELL, 1.0 / _GRID_CELL])
    dims = np.array(_GRID_DIMS, dtype=np.int64)
    start, listed = _build_grid(prims, reach, grid, dims)
    low, high = grid[:3], grid[:3] + dims * _GRID_CELL
    corners = low + _GRID_CELL * rng.integers(0, dims + 1, (3000, 3))
    points = np.concatenate([rng.uniform(low - 0.3, high + 0.3, (20000, 3)), corners])
    d = points[:, None, :] - prims[None, :, :3]
    near = ((d**2).sum(-1) <= (reach + prims[:, 15]) ** 2) & (np.abs(d) <= prims[:, 16:19] + reach).all(-1)
    cells = np.array([_grid_cell(grid, dims, *p) for p in points])
    lists = [set(listed[start[c] : start[c + 1]]) for c in cells]
    missed = [(n, i) for n, i in zip(*near.nonzero(), strict=True) if i not in lists[n]]
    assert not missed, f"primitives missing from their cells' lists (point, primitive): {missed[:5]}"
    outside = cells == dims.prod()
    assert outside.any() and all(len(lists[n]) == len(prims) for n in outside.nonzero()[0])
    inside = [len(lists[n]) for n in (~outside).nonzero()[0]]
    assert near.sum() > 500 and np.mean(inside) < 0.3 * len(prims)  # and inside the grid it prunes


@pytest.mark.parametrize("margin", [0.0, 0.005, 0.02])
def test_fast_path_agrees_with_torch_path(rng, random_configs, margin):
    cub, cyl = random_clutter(rng, 12, 6)
    qs = random_configs(3000)
    checker = PlannerCollisionChecker(cub, cyl, margin=margin)
    fast = checker.valid_batch(qs)
    q = torch.as_tensor(qs)
    torch_valid = (~scene_collision(q, *_batched(cub, cyl, len(qs)), margin=margin) & ~self_collision(q)).numpy()
    assert 0.05 < fast.mean() < 0.95  # both verdicts occur
    np.testing.assert_array_equal(fast, torch_valid)
    singles = np.array([checker.is_valid(x) for x in qs[:300]])
    np.testing.assert_array_equal(singles, fast[:300])


def test_margin_threshold_is_the_clearance():
    q = C.NEUTRAL_CONFIG
    ee = frame_pose(torch.as_tensor(q)[None])[0, :3, 3].numpy()
    cub, cyl = pack_scene([Cuboid(ee + np.array([0.0, 0.0, -0.05]), (0.3, 0.3, 0.02))], [])
    clearance = float(scene_clearance(torch.as_tensor(q)[None], *_batched(cub, cyl, 1)))
    assert 0.0 < clearance < 0.05  # the torch path is exact below 5 cm
    assert PlannerCollisionChecker(cub, cyl, margin=clearance - 1e-4).is_valid(q)
    assert not PlannerCollisionChecker(cub, cyl, margin=clearance + 1e-4).is_valid(q)
    assert not bool(scene_collision(torch.as_tensor(q)[None], *_batched(cub, cyl, 1), margin=clearance - 1e-4))
    assert bool(scene_collision(torch.as_tensor(q)[None], *_batched(cub, cyl, 1), margin=clearance + 1e-4))


def test_motion_check_finds_a_collision_between_free_endpoints():
    q0 = C.NEUTRAL_CONFIG.copy()
    q1 = q0.copy()
    q0[0], q1[0] = -1.2, 1.2  # swing joint 1 across the front of the robot
    ee = frame_pose(torch.as_tensor(C.NEUTRAL_CONFIG)[None])[0, :3, 3].numpy()
    # A post right where the mid-swing gripper is, wider than the open fingers (a 5 cm one fits between them).
    cub, cyl = pack_scene([Cuboid(ee, (0.1, 0.1, 0.1))], [])
    checker = PlannerCollisionChecker(cub, cyl)
    assert checker.is_valid(q0) and checker.is_valid(q1)
    assert not checker.is_valid(C.NEUTRAL_CONFIG)
    assert not checker.motion_valid(q0, q1, resolution=0.02)
    # Moving away from the post on the other side is fine.
    q2 = q1.copy()
    q2[0] = 2.0
    assert checker.motion_valid(q1, q2, resolution=0.02)


def test_clearance_is_differentiable(random_configs, rng):
    cub, cyl = random_clutter(rng)
    q = torch.as_tensor(random_configs(8)).requires_grad_(True)
    loss = torch.relu(0.03 - sphere_clearances(q, *_batched(cub, cyl, 8))).sum() + torch.relu(-self_clearance(q)).sum()
    loss.backward()
    assert torch.isfinite(q.grad).all()


def test_self_collision_fast_and_torch_agree_without_obstacles(random_configs):
    qs = random_configs(3000)
    empty = PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9)))
    fast = empty.valid_batch(qs)
    torch_free = ~self_collision(torch.as_tensor(qs)).numpy()
    assert 0.05 < fast.mean() < 0.99
    np.testing.assert_array_equal(fast, torch_free)
    no_self = PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9)), self_collision=False)
    assert no_self.valid_batch(qs).all()


def test_self_collision_shortcuts_decide_as_every_pair(rng, random_configs):
    """The self test's exact shortcuts (`fast._self_tables`): link pairs shown apart over the joint limits are
    skipped only inside them, and the two-joint table decides only beyond its band; the verdicts are those of
    testing every pair, inside the limits, near contact and up to a radian beyond the limits."""
    import inspect

    import lerobot_avoid_everything.collision.fast as fast

    checker = PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9)))
    names = list(inspect.signature(fast._batch_valid.py_func).parameters)[1:-1]
    args = list(checker._args)
    groups = args[names.index("pair_groups")]
    every_pair = list(args)
    every_pair[names.index("pair_groups")] = np.concatenate([groups[:, :4], np.full((len(groups), 1), -1)], axis=1)
    assert (groups[:, 4] == fast._SELF_FREE).sum() >= 5 and (groups[:, 4] >= 0).sum() >= 1

    inside = random_configs(60_000)
    beyond = rng.uniform(C.JOINT_LIMITS_LOWER - 1.0, C.JOINT_LIMITS_UPPER + 1.0, (60_000, 7))
    r = fast._RobotArrays.get()
    for qs in (inside, beyond):
        got, want = np.empty(len(qs), dtype=np.int64), np.empty(len(qs), dtype=np.int64)
        fast._batch_valid(qs, *args, got)
        fast._batch_valid(qs, *every_pair, want)
        np.testing.assert_array_equal(got, want)
        assert 0.2 < (got == 1).mean() < 0.95
    verdicts = [fast._self_table_verdict(q, r.self_table_index, r.self_table_grid, r.self_table, 0) for q in inside]
    assert set(verdicts) == {-1, 0, 1}  # the table decides both ways, and defers near contact
    # Beyond the limits a pair shown apart inside them can meet: the shortcut must not apply there.
    free_groups = groups[groups[:, 4] == fast._SELF_FREE]
    only_free = list(every_pair)
    only_free[names.index("pair_groups")] = np.concatenate([free_groups[:, :4], np.full((len(free_groups), 1), -1)], 1)
    for qs, meets in ((inside, False), (beyond, True)):
        out = np.empty(len(qs), dtype=np.int64)
        fast._batch_valid(qs, *only_free, out)
        assert (out == 0).any() == meets


def test_sphere_model_agrees_with_mujoco_meshes():
    """Thousands of random configurations in random clutter: the spheres must not miss MuJoCo's contacts."""
    report = validate(num_scenes=8, configs_per_scene=300, seed=11)
    assert report["configurations"] == 2400
    assert 0.05 < report["mujoco_collision_rate"] < 0.9
    assert report["false_negatives"] == 0
    assert report["agreement"] >= 0.95


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: PlannerCollisionChecker(np.zeros((2, 9)), np.zeros((0, 9))), "`cuboids`"),
        (lambda: PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((1, 10))), "`cylinders`"),
        (lambda: PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9)), margin=-1.0), "`margin`"),
        (lambda: PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9))).is_valid(np.zeros(6)), "`q`"),
        (lambda: PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9))).is_valid(np.full(7, np.nan)), "`q`"),
        (lambda: PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9))).valid_batch(np.zeros((3, 8))), "`qs`"),
        (
            lambda: PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9))).motion_valid(
                np.zeros(7), np.full(7, np.nan)
            ),
            "`q1`",
        ),
        (
            lambda: PlannerCollisionChecker(np.zeros((0, 10)), np.zeros((0, 9))).motion_valid(
                np.zeros(7), np.zeros(7), 0.0
            ),
            "`resolution`",
        ),
        (lambda: scene_clearance(torch.zeros(2, 7), torch.zeros(3, 1, 10), torch.zeros(3, 0, 9)), "`cuboids`"),
        (lambda: self_clearance(torch.zeros(2, 7, dtype=torch.int32)), "`q`"),
    ],
)
def test_bad_input_is_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()
