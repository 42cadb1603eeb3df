"""The simulated Panda scene: the project's MuJoCo Panda, the obstacles, a depth camera and a view camera.

Built per episode with MjSpec (obstacles change with the problem), the gripper fixed open as in the robot
description. No actuators: the env sets each commanded configuration exactly (the paper's rollout protocol)
and MuJoCo only computes the kinematics, renders and reports contacts.
"""

from __future__ import annotations

import numpy as np

from lerobot_avoid_everything.geometry.camera import (
    DEPTH_CAMERA_FOVY_DEG,
    DEPTH_CAMERA_POSITION,
    DEPTH_CAMERA_TARGET,
    look_at_rotation,
)
from lerobot_avoid_everything.robot.mujoco_model import OBSTACLE_GROUP, add_obstacles, panda_spec

DEPTH_CAMERA = "depth_camera"
VIEW_CAMERA = "view"
VISUAL_MARKER_GROUP = 1  # rendered by default (MuJoCo shows groups 0-2)


def scene_model(cuboids: np.ndarray, cylinders: np.ndarray, visual: bool = True, target: np.ndarray | None = None):
    """Compiled `(model, obstacle_geom_ids)` of the Panda in the scene given as contract arrays `(K, 10)`, `(M, 9)`.

    `target` (xyz + wxyz) adds a small visual-only marker so rendered rollouts show where the gripper should go
    (it never collides, and the depth camera's segmentation drops it).
    """
    import mujoco

    spec = panda_spec(visual=visual)
    if target is not None:
        spec.worldbody.add_geom(
            name="target_marker",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.015, 0, 0],
            pos=list(target[:3]),
            contype=0,
            conaffinity=0,
            group=VISUAL_MARKER_GROUP,
            rgba=[0.1, 0.8, 0.2, 0.9],
        )
    names = add_obstacles(spec, cuboids, cylinders)
    spec.worldbody.add_camera(name=DEPTH_CAMERA, pos=list(DEPTH_CAMERA_POSITION), fovy=DEPTH_CAMERA_FOVY_DEG)
    spec.worldbody.add_camera(name=VIEW_CAMERA, pos=[-0.4, -1.7, 1.4], fovy=50.0)  # behind and beside the robot
    spec.worldbody.add_light(pos=[0.5, 0.0, 3.0], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    model = spec.compile()
    for cam in (DEPTH_CAMERA, VIEW_CAMERA):  # aim both at the workspace in front of the robot
        look_at(model, cam, np.array(DEPTH_CAMERA_TARGET))
    obstacle_ids = np.array([model.geom(n).id for n in names], dtype=np.int64)
    assert all(model.geom_group[i] == OBSTACLE_GROUP for i in obstacle_ids)
    return model, obstacle_ids


def look_at(model, camera: str, target: np.ndarray) -> None:
    """Point `camera` (MuJoCo cameras look along their −z, y up) at `target`, in place."""
    import mujoco

    cam = model.camera(camera)
    R = look_at_rotation(cam.pos, target)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R.reshape(-1))
    cam.quat[:] = quat
