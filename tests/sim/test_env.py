import gymnasium as gym
import numpy as np
import pytest
import torch

import lerobot_avoid_everything.sim  # noqa: F401  (registers the gymnasium ids)
from lerobot_avoid_everything.geometry.sdf import scene_sdf
from lerobot_avoid_everything.scenes import FAMILIES


def test_every_family_is_registered():
    for family in FAMILIES:
        assert f"AvoidEverything/{family}-v0" in gym.registry


def test_scene_observation_and_position_servos_track_a_command():
    env = gym.make("AvoidEverything/tabletop-v0", disable_env_checker=True)
    obs, info = env.reset(seed=2)
    assert obs["agent_pos"].shape == (7,) and obs["target"].shape == (7,)
    assert obs["scene.cuboids"].shape == (40, 10) and obs["scene.cylinders"].shape == (16, 9)
    assert env.observation_space.contains(obs)
    q0 = obs["agent_pos"].astype(np.float64)
    cmd = q0 + np.array([0.05, -0.05, 0.05, 0.05, -0.05, 0.05, 0.05])  # one expert-sized step per joint
    obs, reward, terminated, truncated, info = env.step(cmd)
    moved = np.abs(obs["agent_pos"] - q0)
    assert (moved > 0.02).all()  # the servos move within one 1/18 s step ...
    for _ in range(5):
        obs, *_ = env.step(cmd)
    np.testing.assert_allclose(obs["agent_pos"], cmd, atol=2e-3)  # ... and settle on the command
    assert set(info) >= {"is_success", "reached", "sphere_collision", "mesh_penetration", "position_error"}
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (240, 320, 3) and frame.std() > 1  # a real picture
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(7, np.nan))
    env.close()


def test_depth_cloud_lies_on_the_obstacles_and_the_camera_moves_per_episode():
    env = gym.make("AvoidEverything/cubby-v0", obs_type="depth", camera_size=(120, 160), disable_env_checker=True)
    clouds, cams = [], []
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        cloud = obs["environment_state"]
        assert cloud.shape == (4096, 3) and cloud.dtype == np.float32
        p = env.unwrapped.problem
        sdf = scene_sdf(torch.as_tensor(cloud)[None].double(), torch.as_tensor(p.cuboids)[None].double(),
                        torch.as_tensor(p.cylinders)[None].double())  # fmt: skip
        assert sdf.abs().max() < 0.01  # on the obstacles' surfaces (the robot and background are removed)
        points, origin = env.unwrapped.camera_points()
        assert len(points) > 1000
        clouds.append(cloud)
        cams.append(origin)
    assert np.linalg.norm(cams[0] - cams[1]) > 1e-3  # randomised camera pose per episode
    env.close()


def test_bad_env_arguments_are_named():
    with pytest.raises(ValueError, match="task"):
        gym.make("AvoidEverything/cubby-v0", task="kitchen", disable_env_checker=True)
    with pytest.raises(ValueError, match="obs_type"):
        gym.make("AvoidEverything/cubby-v0", obs_type="rgb", disable_env_checker=True)
