"""The collision model where grasps happen: a few millimetres from shelf walls, box sides and table undersides.

MuJoCo's mesh contacts (convex hulls) are the judge; the planner's checker and the torch path must agree with
them, and with each other, on grasps just clear of a wall and on the same grasps pushed into it.
"""

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.collision.batched import scene_clearance
from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
from lerobot_avoid_everything.collision.mujoco_validation import MeshCollisions
from lerobot_avoid_everything.collision.tight_grasps import penetrating, tight_grasp_set


def _torch_free(case_cub, case_cyl, q: np.ndarray) -> bool:
    cub = torch.as_tensor(case_cub)[None]
    cyl = torch.as_tensor(case_cyl)[None]
    return bool(scene_clearance(torch.as_tensor(q)[None], cub, cyl)[0] >= 0.0)


def _fast_free(case_cub, case_cyl, q: np.ndarray) -> bool:
    return PlannerCollisionChecker(case_cub, case_cyl, self_collision=False).is_valid(q)


@pytest.fixture(scope="module")
def shelf_grasps_7mm():
    return tight_grasp_set(8, seed=3, kinds=("shelf",), gaps=(0.007, 0.007))


def test_a_grasp_7mm_from_a_shelf_wall_is_accepted_and_1mm_inside_it_rejected(shelf_grasps_7mm):
    for case in shelf_grasps_7mm:
        assert case.clearance == pytest.approx(0.007, abs=0.0003)
        assert MeshCollisions(case.cuboids, case.cylinders).penetration(case.q) == 0.0
        assert _fast_free(case.cuboids, case.cylinders, case.q)
        assert _torch_free(case.cuboids, case.cylinders, case.q)
        inside = penetrating(case, 0.001)
        assert inside is not None
        q_inside, depth = inside
        assert depth > 0.0005  # MuJoCo: the meshes overlap the wall
        assert not _fast_free(case.cuboids, case.cylinders, q_inside)
        assert not _torch_free(case.cuboids, case.cylinders, q_inside)


def test_the_former_60_spheres_refuse_those_grasps(shelf_grasps_7mm):
    """Why the scene set exists: the conservative set (now only for self-collision) calls them collisions."""
    from lerobot_avoid_everything.robot.spheres import sphere_model

    former = sphere_model().self_set
    refused = [
        not PlannerCollisionChecker(c.cuboids, c.cylinders, self_collision=False, scene_spheres=former).is_valid(c.q)
        for c in shelf_grasps_7mm
    ]
    assert sum(refused) >= len(refused) // 2


def test_checker_torch_and_meshes_agree_on_hard_cases():
    """Fixed hard cases of every kind: clear by 5–15 mm (all accept), and pushed 1 and 3 mm into the wall
    (all reject wherever MuJoCo finds more than half a millimetre of penetration)."""
    cases = tight_grasp_set(18, seed=11)
    verdicts = []
    for case in cases:
        fast = _fast_free(case.cuboids, case.cylinders, case.q)
        assert fast and _torch_free(case.cuboids, case.cylinders, case.q), (case.kind, case.clearance)
        verdicts.append(fast)
        for q, depth in [v for v in (penetrating(case, 0.001), penetrating(case, 0.003)) if v]:
            fast = _fast_free(case.cuboids, case.cylinders, q)
            assert fast == _torch_free(case.cuboids, case.cylinders, q), (case.kind, depth)
            if depth > 0.0005:
                assert not fast, (case.kind, depth)
            verdicts.append(fast)
    assert len(verdicts) >= 45 and 0 < np.mean(verdicts) < 1


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="`kinds`"):
        tight_grasp_set(1, kinds=("drawer",))
    with pytest.raises(ValueError, match="`gaps`"):
        tight_grasp_set(1, gaps=(0.01, 0.005))
