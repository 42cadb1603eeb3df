import json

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


def test_scene_observation_and_the_command_is_executed_exactly():
    env = gym.make("AvoidEverything/tabletop-v0", disable_env_checker=True)
    obs, info = env.reset(seed=2)
    assert obs["agent_pos"].shape == (7,) and obs["target"].shape == (7,)
    assert obs["scene.cuboids"].shape == (40, 10) and obs["scene.cylinders"].shape == (16, 9)
    assert env.observation_space.contains(obs)
    q0 = obs["agent_pos"].astype(np.float64)
    cmd = q0 + np.array([0.05, -0.05, 0.05, 0.05, -0.05, 0.05, 0.05])  # one expert-sized step per joint
    obs, reward, terminated, truncated, info = env.step(cmd)
    np.testing.assert_allclose(obs["agent_pos"], cmd, atol=1e-6)  # the next state is the command, in one step
    hi = np.asarray(env.unwrapped.action_space.high, dtype=np.float64)
    obs, *_ = env.step(hi + 0.5)  # beyond the limits: clipped onto them, not tracked past them
    np.testing.assert_allclose(obs["agent_pos"], hi, atol=1e-6)
    assert set(info) >= {"is_success", "reached", "sphere_collision", "mesh_penetration", "position_error"}
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (240, 320, 3) and frame.std() > 1  # a real picture
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(7, np.nan))
    env.close()


def test_expert_dataset_actions_replayed_through_the_env_are_followed_and_reach(cubby_dataset):
    """The expert's own demonstrations, sent action by action: followed within 0.01 rad every step, every
    target reached, never flagged as colliding (sphere model)."""
    from lerobot_avoid_everything.data.frames import read_frames
    from lerobot_avoid_everything.evaluation.runner import dataset_problems

    root, _ = cubby_dataset
    splits = json.loads((root / "meta" / "info.json").read_text())["splits"]
    ordered = sorted(splits, key=lambda name: int(splits[name].split(":")[0]))  # episode ranges, in order
    problems = [p for name in ordered for p in dataset_problems(root, name)]
    frames = read_frames(root, ["episode_index", "frame_index", "action"])
    episodes = np.unique(frames["episode_index"])
    assert len(problems) == len(episodes) >= 3
    for ep, problem in zip(episodes, problems, strict=True):
        rows = np.nonzero(frames["episode_index"] == ep)[0]
        actions = frames["action"][rows[np.argsort(frames["frame_index"][rows])]].astype(np.float64)
        env = gym.make(f"AvoidEverything/{problem.family}-v0", episode_length=70, disable_env_checker=True)
        obs, info = env.reset(seed=0, options={"problem": problem})
        reached = False
        for a in actions:
            obs, _, terminated, truncated, info = env.step(a)
            assert np.abs(obs["agent_pos"] - a).max() < 0.01
            assert not info["sphere_collision"]
            if terminated:
                reached = True
                break
        env.close()
        assert reached, f"episode {ep}: final position error {info['position_error']:.4f} m"


def test_depth_cloud_lies_on_the_obstacles_and_the_camera_moves_per_episode():
    env = gym.make("AvoidEverything/cubby-v0", obs_type="depth", camera_size=(120, 160), disable_env_checker=True)
    clouds, cams = [], []
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        cloud = obs["environment_state"]
        assert cloud.shape == (4096, 3) and cloud.dtype == np.float32
        p = env.unwrapped.problem
        sdf = scene_sdf(
            torch.as_tensor(cloud)[None].double(),
            torch.as_tensor(p.cuboids)[None].double(),
            torch.as_tensor(p.cylinders)[None].double(),
        )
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
