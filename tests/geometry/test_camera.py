"""The depth camera's model (`geometry.camera`): its poses are the env's, its rays meet the primitives where they
are, and what it shows is what the rendered camera shows."""

import math

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.geometry import Cuboid, Cylinder, pack_scene, sample_scene_surface, scene_sdf
from lerobot_avoid_everything.geometry.camera import (
    default_camera_pose,
    first_hits,
    look_at_rotation,
    random_camera_poses,
    randomized_camera_pose,
    sample_camera_view,
)


def _scene(cuboids, cylinders=()):
    cub, cyl = pack_scene(list(cuboids), list(cylinders), max_cuboids=4, max_cylinders=2)
    return torch.as_tensor(cub)[None].double(), torch.as_tensor(cyl)[None].double()


def test_the_randomised_pose_is_the_env_camera():
    import mujoco

    from lerobot_avoid_everything.sim.depth import randomize_camera
    from lerobot_avoid_everything.sim.model import DEPTH_CAMERA, scene_model

    cub, cyl = pack_scene([Cuboid((0.6, 0.0, 0.2), (0.2, 0.2, 0.4))], [], max_cuboids=1, max_cylinders=0)
    model, _ = scene_model(cub, cyl, visual=False)
    R0 = np.zeros(9)
    mujoco.mju_quat2Mat(R0, model.camera(DEPTH_CAMERA).quat)
    position, R = default_camera_pose()
    np.testing.assert_allclose(model.camera(DEPTH_CAMERA).pos, position, atol=1e-12)
    np.testing.assert_allclose(R0.reshape(3, 3), R, atol=1e-9)
    for seed in range(3):
        randomize_camera(model, np.random.default_rng(seed))
        mujoco.mju_quat2Mat(R0, model.camera(DEPTH_CAMERA).quat)
        p, R = randomized_camera_pose(position, default_camera_pose()[1], np.random.default_rng(seed))
        np.testing.assert_allclose(model.camera(DEPTH_CAMERA).pos, p, atol=1e-9)
        np.testing.assert_allclose(R0.reshape(3, 3), R, atol=1e-9)
        model, _ = scene_model(cub, cyl, visual=False)  # a fresh camera for the next draw
    positions, rotations = random_camera_poses(64, np.random.default_rng(0))
    assert positions.shape == (64, 3) and rotations.shape == (64, 3, 3)
    np.testing.assert_allclose(
        rotations @ rotations.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (64, 3, 3)), atol=1e-9
    )
    assert np.ptp(positions[:, 1]) > 0.5 and np.ptp(positions[:, 2]) > 0.2  # the draws spread (shifts ±25 cm)


def test_rays_meet_boxes_and_cylinders_where_they_are():
    s = math.sqrt(0.5)
    origin = torch.tensor([[2.0, 0.0, 0.5]], dtype=torch.float64)
    ray = torch.tensor([[[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)  # at the scene, and up (a miss)
    cases = [
        (_scene([Cuboid((1.0, 0.0, 0.5), (0.2, 0.2, 0.2))]), 0.9),
        (
            _scene([Cuboid((1.0, 0.0, 0.5), (0.2, 0.2, 0.2), (math.cos(math.pi / 8), 0, 0, math.sin(math.pi / 8)))]),
            1 - 0.1 * math.sqrt(2),
        ),
        (_scene([], [Cylinder((1.0, 0.0, 0.5), 0.1, 0.4)]), 0.9),  # its side
        (_scene([], [Cylinder((1.0, 0.0, 0.5), 0.1, 0.4, (s, 0.0, s, 0.0))]), 0.8),  # lying along x: its cap
        (_scene([Cuboid((0.5, 0.0, 0.5), (0.2, 0.2, 0.2))], [Cylinder((1.0, 0.0, 0.5), 0.1, 0.4)]), 0.9),  # nearest
    ]
    for (cub, cyl), expected in cases:
        t = first_hits(origin, ray, cub, cyl)
        assert t[0, 0].item() == pytest.approx(expected, abs=1e-6)  # the packed scene is float32
        assert math.isinf(t[0, 1].item())
    cub, cyl = _scene([Cuboid((1.0, 0.0, 0.5), (0.2, 0.2, 0.2))])
    assert math.isinf(first_hits(origin, ray, torch.zeros_like(cub), cyl)[0, 0].item())  # padding is never met


def test_a_view_shows_only_surfaces_in_front():
    # A small box in front of a wall, both facing the camera down the x axis.
    cub, cyl = _scene([Cuboid((0.0, 0.0, 0.5), (0.1, 1.6, 1.0)), Cuboid((1.0, 0.0, 0.5), (0.2, 0.2, 0.2))])
    cam = torch.tensor([[3.0, 0.0, 0.5]], dtype=torch.float64)
    R = torch.as_tensor(look_at_rotation(cam[0].numpy(), np.array([0.0, 0.0, 0.5])))[None]
    pts = sample_camera_view(cub, cyl, 2000, cam, R, torch.Generator().manual_seed(0))[0]
    assert scene_sdf(pts[None], cub, cyl).abs().max() < 1e-6  # on the surfaces
    assert (pts[:, 0] >= 0.05 - 1e-9).all()  # nothing of the wall's back nor of the far sides
    on_wall = pts[(pts[:, 0] - 0.05).abs() < 1e-6]
    on_box = pts[(pts[:, 0] - 1.1).abs() < 1e-6]
    assert len(on_wall) > 100 and len(on_box) > 100
    # The box's shadow on the wall, seen from the camera: a point there would lie on a ray through the box.
    scale = 2.95 / 1.9  # from the box's front face (x = 1.1) to the wall's (x = 0.05), by similar triangles
    shadow = ((on_wall[:, 1].abs() < 0.1 * scale - 1e-3) & ((on_wall[:, 2] - 0.5).abs() < 0.1 * scale - 1e-3)).sum()
    assert shadow == 0
    # The full-surface sample of the same scene does put points there: the test can fail.
    full = sample_scene_surface(cub, cyl, 2000, torch.Generator().manual_seed(0))[0]
    full_wall = full[(full[:, 0] - 0.05).abs() < 1e-6]
    assert ((full_wall[:, 1].abs() < 0.1) & ((full_wall[:, 2] - 0.5).abs() < 0.1)).sum() > 0


@pytest.mark.parametrize("family", ["tabletop", "cubby"])
def test_the_model_shows_what_the_rendered_camera_shows(family):
    """Same scene, same camera pose: the model's points lie where the rendered camera's do, and they cover as much
    of the scene; the whole-surface cloud of the training data does neither."""
    from scipy.spatial import cKDTree

    from lerobot_avoid_everything.sim.env import AvoidEverythingEnv
    from lerobot_avoid_everything.sim.model import DEPTH_CAMERA

    precision, coverage = [], []
    for seed in range(2):
        env = AvoidEverythingEnv(task=family, obs_type="depth", render_mode=None)
        obs, _ = env.reset(seed=seed)
        e = env.unwrapped
        cam = e.model.camera(DEPTH_CAMERA).id
        cub = torch.as_tensor(e.problem.cuboids)[None].double()
        cyl = torch.as_tensor(e.problem.cylinders)[None].double()
        pos = torch.as_tensor(e.data.cam_xpos[cam])[None]
        R = torch.as_tensor(e.data.cam_xmat[cam].reshape(3, 3))[None]
        rendered = obs["environment_state"]  # the env's cloud: 4,096 of the pixels
        pixels = e._camera.points(e.data)  # every obstacle pixel of the same frame
        env.close()
        view = sample_camera_view(cub, cyl, len(rendered), pos, R, torch.Generator().manual_seed(seed))[0].numpy()
        full = sample_scene_surface(cub, cyl, len(rendered), torch.Generator().manual_seed(seed))[0].numpy()
        dense = sample_scene_surface(cub, cyl, 20000, torch.Generator().manual_seed(99))[0].numpy()
        near_rendered = cKDTree(pixels)

        def covered(cloud, dense=dense):
            return (cKDTree(cloud).query(dense)[0] < 0.02).mean()

        precision.append(((near_rendered.query(view)[0] < 0.01).mean(), (near_rendered.query(full)[0] < 0.01).mean()))
        coverage.append((covered(view), covered(rendered), covered(full)))
    (p_view, p_full), (c_view, c_rendered, c_full) = np.mean(precision, 0), np.mean(coverage, 0)
    assert p_view > 0.95 and p_full < 0.6, (p_view, p_full)
    assert abs(c_view - c_rendered) < 0.25 * c_rendered < c_full - c_rendered, (c_view, c_rendered, c_full)
