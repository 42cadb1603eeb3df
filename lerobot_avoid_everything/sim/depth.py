"""Partial observation from a simulated depth camera (appendix B; shared/reference/FACTS.md §7).

The camera starts at a predefined pose facing the robot and the obstacles; each episode rotates it by up to
30° about the world z axis and 10° about its own x axis, around a pivot 1 m in front of it, and translates it
by up to 25 cm along the world y and z axes (`geometry.camera`, which also models what it sees, for training).
Depth is rendered offscreen, the robot and the background are removed by MuJoCo's segmentation, and the
remaining pixels are back-projected to the base frame and downsampled to the policy's
`observation.environment_state` (4,096 points by default).
"""

from __future__ import annotations

import numpy as np

from lerobot_avoid_everything.geometry.camera import CameraRandomization, randomized_camera_pose
from lerobot_avoid_everything.sim.model import DEPTH_CAMERA

__all__ = ["CameraRandomization", "DepthCamera", "downsample", "randomize_camera"]


def randomize_camera(model, rng: np.random.Generator, spec: CameraRandomization | None = None) -> None:
    """Perturb the depth camera of `model` in place (`geometry.camera.randomized_camera_pose`)."""
    import mujoco

    cam = model.camera(DEPTH_CAMERA)
    R0 = np.zeros(9)
    mujoco.mju_quat2Mat(R0, cam.quat)
    pos, R = randomized_camera_pose(cam.pos.copy(), R0.reshape(3, 3), rng, spec)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R.reshape(-1))
    cam.pos[:], cam.quat[:] = pos, quat


class DepthCamera:
    """Renders depth + segmentation of the depth camera and turns it into an obstacle cloud in the base frame."""

    def __init__(self, model, obstacle_geom_ids: np.ndarray, height: int = 480, width: int = 640):
        import mujoco

        self.model, self.height, self.width = model, height, width
        self.obstacles = np.zeros(model.ngeom, dtype=bool)
        self.obstacles[obstacle_geom_ids] = True
        self._depth = mujoco.Renderer(model, height, width)
        self._depth.enable_depth_rendering()
        self._seg = mujoco.Renderer(model, height, width)
        self._seg.enable_segmentation_rendering()

    def close(self) -> None:
        self._depth.close()
        self._seg.close()

    def points(self, data) -> np.ndarray:
        """All obstacle points seen by the camera, `(N, 3)` float32, base frame (the world frame here)."""
        import mujoco

        self._depth.update_scene(data, camera=DEPTH_CAMERA)
        depth = self._depth.render()
        self._seg.update_scene(data, camera=DEPTH_CAMERA)
        seg = self._seg.render()
        geom = seg[..., 0]
        is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        keep = is_geom & (geom >= 0) & self.obstacles[np.clip(geom, 0, None)] & (depth > 0)
        v, u = np.nonzero(keep)
        d = depth[v, u].astype(np.float64)
        cam = self.model.camera(DEPTH_CAMERA)
        f = 0.5 * self.height / np.tan(np.deg2rad(self.model.cam_fovy[cam.id]) / 2)
        x = (u + 0.5 - self.width / 2) / f * d
        y = -(v + 0.5 - self.height / 2) / f * d
        pts_cam = np.stack([x, y, -d], axis=1)
        R = data.cam_xmat[cam.id].reshape(3, 3)
        return (pts_cam @ R.T + data.cam_xpos[cam.id]).astype(np.float32)


def downsample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Exactly `n` points: a uniform subset, or every point plus random repeats when fewer are visible."""
    if len(points) == 0:
        raise RuntimeError("the depth camera sees no obstacle point (camera pose or scene is off)")
    if len(points) >= n:
        return points[rng.choice(len(points), n, replace=False)]
    return np.concatenate([points, points[rng.integers(0, len(points), n - len(points))]])
