"""`AvoidEverythingEnv`: a gymnasium reaching task for the Panda in MuJoCo, in the data contract's keys.

Each episode is one problem: a scene of the task's family, a start configuration and a target pose, either
sampled from the episode seed or given as `options["problem"]` (the evaluation runner passes its problem
set). Actions are the next absolute joint configuration (rad, what `select_action` returns); each step sets
it exactly, clipped to the joint limits (the paper's rollout protocol, FACTS §7): MuJoCo renders and judges
contacts, it does not filter the command; dynamics belong to the real arm only. Observations (LeRobot's
`preprocess_observation` maps them):
- `agent_pos (7,)` → `observation.state`; `target (7,)` → `observation.target`;
- `goal (7,)` → `observation.goal`: the problem's goal configuration, chosen once per episode at reset by
  `task.choose_goal` from the start and what this observation type shows (the primitives, or the camera's
  cloud: never the true scene behind it), unless the problem gives one (`EpisodeProblem.goal`);
- `obs_type="scene"`: `scene.cuboids (40, 10)`, `scene.cylinders (16, 9)` → `observation.scene.*`;
- `obs_type="depth"`: `environment_state (4096, 3)` from the randomised depth camera (sim/depth.py).
An episode terminates when the gripper reaches the target (1 cm, 15°; FACTS §7) and is truncated after
`episode_length` steps (70, the paper's protocol). `info["is_success"]`: reached with no collision so far
(sphere model). `info` also carries the per-step collision flags (sphere model and MuJoCo mesh contacts).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from lerobot_avoid_everything.collision.mujoco_validation import MeshCollisions
from lerobot_avoid_everything.contract import (
    ENV_CLOUD,
    ENV_GOAL,
    ENV_SCENE_CUBOIDS,
    ENV_SCENE_CYLINDERS,
    ENV_STATE,
    ENV_TARGET,
    MAX_CUBOIDS,
    MAX_CYLINDERS,
)
from lerobot_avoid_everything.geometry.camera import DEPTH_CLOUD_POINTS, DEPTH_IMAGE_SHAPE
from lerobot_avoid_everything.geometry.scene import CUBOID_DIM, CYLINDER_DIM
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.task import (
    DEFAULT_FPS,
    EPISODE_LENGTH,
    choose_goal,
    is_reached,
    observed_checker,
    pose_errors,
)


@dataclass
class EpisodeProblem:
    """What an episode needs: the scene as contract arrays, the start and the target pose (xyz + wxyz); a
    goal configuration (7,) when the caller already has one (else the env chooses it by `task.choose_goal`)."""

    cuboids: np.ndarray
    cylinders: np.ndarray
    start: np.ndarray
    target: np.ndarray
    family: str = ""
    problem_type: str = ""
    goal: np.ndarray | None = None


def sample_problem(family: str, rng: np.random.Generator) -> EpisodeProblem:
    from lerobot_avoid_everything.scenes import sample_scene_and_problems

    scene, problems = sample_scene_and_problems(family, rng, 1)
    cub, cyl = scene.arrays(MAX_CUBOIDS, MAX_CYLINDERS)
    p = problems[0]
    return EpisodeProblem(cub, cyl, p.start, p.target_pose, family, p.problem_type)


class AvoidEverythingEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": DEFAULT_FPS}

    def __init__(
        self,
        task: str = "cubby",
        obs_type: str = "scene",
        episode_length: int = EPISODE_LENGTH,
        fps: int = DEFAULT_FPS,
        num_cloud_points: int = DEPTH_CLOUD_POINTS,
        render_mode: str | None = "rgb_array",
        camera_size: tuple[int, int] = DEPTH_IMAGE_SHAPE,
        render_size: tuple[int, int] = (240, 320),
    ):
        from lerobot_avoid_everything.scenes import FAMILIES

        if task not in FAMILIES:
            raise ValueError(f"`task` must be one of {sorted(FAMILIES)}, got {task!r}")
        if obs_type not in ("scene", "depth"):
            raise ValueError(f"`obs_type` must be 'scene' or 'depth', got {obs_type!r}")
        self.task, self.obs_type, self.fps = task, obs_type, fps
        self._max_episode_steps = episode_length
        self.num_cloud_points, self.camera_size, self.render_size = num_cloud_points, camera_size, render_size
        self.render_mode = render_mode
        self.task_description = f"reach the target pose in a {task} scene without collision"
        lo, hi = np.asarray(C.JOINT_LIMITS_LOWER, np.float32), np.asarray(C.JOINT_LIMITS_UPPER, np.float32)
        self.action_space = gym.spaces.Box(lo, hi, dtype=np.float32)
        spaces = {
            ENV_STATE: gym.spaces.Box(lo, hi, dtype=np.float32),
            ENV_TARGET: gym.spaces.Box(-np.inf, np.inf, (7,), np.float32),
            ENV_GOAL: gym.spaces.Box(lo, hi, dtype=np.float32),
        }
        if obs_type == "scene":
            spaces[ENV_SCENE_CUBOIDS] = gym.spaces.Box(-np.inf, np.inf, (MAX_CUBOIDS, CUBOID_DIM), np.float32)
            spaces[ENV_SCENE_CYLINDERS] = gym.spaces.Box(-np.inf, np.inf, (MAX_CYLINDERS, CYLINDER_DIM), np.float32)
        else:
            spaces[ENV_CLOUD] = gym.spaces.Box(-np.inf, np.inf, (num_cloud_points, 3), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.model = self.data = self.problem = None
        self._camera = self._view = None

    # -- episode ---------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        import mujoco

        from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
        from lerobot_avoid_everything.sim.depth import DepthCamera, randomize_camera
        from lerobot_avoid_everything.sim.model import scene_model

        super().reset(seed=seed)
        options = options or {}
        self.problem = options.get("problem") or sample_problem(self.task, self.np_random)
        self.close()
        self.model, obstacle_ids = scene_model(
            self.problem.cuboids, self.problem.cylinders, target=np.asarray(self.problem.target)
        )
        if self.obs_type == "depth":
            randomize_camera(self.model, self.np_random)
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:7] = self.problem.start
        mujoco.mj_forward(self.model, self.data)
        self._spheres = PlannerCollisionChecker(self.problem.cuboids, self.problem.cylinders, self_collision=False)
        self._mesh = MeshCollisions(self.problem.cuboids, self.problem.cylinders)
        if self.obs_type == "depth":
            self._camera = DepthCamera(self.model, obstacle_ids, *self.camera_size)
            self._cloud = None
        self.goal = self._choose_goal()
        self._steps, self._collided, self._reached = 0, False, False
        info = self._step_info()
        return self._observation(), info

    def step(self, action):
        import mujoco

        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (7,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 7 finite joint positions (rad), got shape {a.shape}: {a}")
        q = C.clamp_to_limits(a)
        self.data.qpos[:7] = q
        mujoco.mj_forward(self.model, self.data)
        self._steps += 1
        info = self._step_info()
        terminated = bool(info["reached"])
        truncated = not terminated and self._steps >= self._max_episode_steps
        return self._observation(), float(terminated and not self._collided), terminated, truncated, info

    def _choose_goal(self) -> np.ndarray:
        """The episode's goal configuration, once per episode: the problem's own, or the rule's from what this
        observation type shows."""
        if self.problem.goal is not None:
            from lerobot_avoid_everything._validation import check_array

            return check_array("problem.goal", self.problem.goal, (7,))
        if self.obs_type == "scene":
            checker = observed_checker(self.problem.cuboids, self.problem.cylinders)
        else:
            checker = observed_checker(cloud=self.cloud())
        return choose_goal(np.asarray(self.problem.target, dtype=np.float64), self.data.qpos[:7].copy(), checker)

    def _step_info(self) -> dict:
        q = self.data.qpos[:7].copy()
        pos, ori = pose_errors(q[None], np.asarray(self.problem.target, dtype=np.float64))
        pos_err, ori_err = float(pos[0]), float(ori[0])
        sphere_hit = not self._spheres.is_valid(q)
        mesh_depth = self._mesh.penetration(q)
        self._collided |= sphere_hit
        reached = bool(is_reached(pos_err, ori_err))
        return {
            "q": q,
            "reached": reached,
            "is_success": bool(reached and not self._collided),
            "sphere_collision": sphere_hit,
            "mesh_penetration": mesh_depth,
            "position_error": pos_err,
            "orientation_error_deg": ori_err,
        }

    def _observation(self) -> dict:
        obs = {
            ENV_STATE: self.data.qpos[:7].astype(np.float32),
            ENV_TARGET: np.asarray(self.problem.target, dtype=np.float32),
            ENV_GOAL: self.goal.astype(np.float32),
        }
        if self.obs_type == "scene":
            obs[ENV_SCENE_CUBOIDS] = np.asarray(self.problem.cuboids, dtype=np.float32)
            obs[ENV_SCENE_CYLINDERS] = np.asarray(self.problem.cylinders, dtype=np.float32)
        else:
            obs[ENV_CLOUD] = self.cloud()
        return obs

    def cloud(self) -> np.ndarray:
        """The obstacle cloud of this episode's camera (static obstacles: rendered once per episode)."""
        from lerobot_avoid_everything.sim.depth import downsample

        if self._cloud is None:
            self._cloud = downsample(self._camera.points(self.data), self.num_cloud_points, self.np_random)
        return self._cloud

    def camera_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Every obstacle point the depth camera sees `(N, 3)` and the camera's position `(3,)` (base frame),
        for map-building baselines."""
        from lerobot_avoid_everything.sim.model import DEPTH_CAMERA

        if self._camera is None:
            raise RuntimeError("camera_points needs obs_type='depth'")
        return self._camera.points(self.data), self.data.cam_xpos[self.model.camera(DEPTH_CAMERA).id].copy()

    def render(self):
        import mujoco

        from lerobot_avoid_everything.sim.model import VIEW_CAMERA

        if self._view is None:
            self._view = mujoco.Renderer(self.model, *self.render_size)
        self._view.update_scene(self.data, camera=VIEW_CAMERA)
        return self._view.render()

    def close(self):
        for r in (self._camera, self._view):
            if r is not None:
                r.close()
        self._camera = self._view = None
