"""A depth camera for machines without one: replays a depth frame through LeRobot's camera interface.

`ReplayDepthCamera` speaks what `FrankaPanda` uses of LeRobot's RealSense camera (`connect`, `read_depth`,
`async_read_depth`, `read_latest_depth`, `latest_timestamp`, `disconnect`) and publishes one stored frame at
`fps` from a background thread, as a live camera watching a static scene would. `stall()` stops publishing
(a hung USB camera), which is what the watchdog must catch. `render_depth_frame` makes such a frame with MuJoCo
from a scene in the data contract, with the camera calibration that goes with it.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lerobot.cameras.camera import Camera
from lerobot.cameras.configs import CameraConfig

from lerobot_avoid_everything.real.cloud import CameraCalibration


@CameraConfig.register_subclass("avoid_everything_replay_depth")
@dataclass
class ReplayDepthCameraConfig(CameraConfig):
    """`depth_file`: a `.npy` depth frame `(H, W)` or `(H, W, 1)` uint16 in device units (e.g. mm).
    `stall_after_s`: stop publishing that long after connecting (a hung camera, for watchdog drills)."""

    depth_file: Path | None = None
    stall_after_s: float | None = None
    fps: int | None = 30
    width: int | None = None
    height: int | None = None

    def __post_init__(self):
        if self.depth_file is None:
            raise ValueError("ReplayDepthCameraConfig needs `depth_file` (a .npy depth frame)")
        if self.fps is None or self.fps <= 0:
            raise ValueError(f"`fps` must be positive, got {self.fps}")
        shape = np.load(self.depth_file, mmap_mode="r").shape  # LeRobot's robot configs need width and height
        if self.height is None:
            self.height = shape[0]
        if self.width is None:
            self.width = shape[1] if len(shape) > 1 else None


class ReplayDepthCamera(Camera):
    def __init__(self, config: ReplayDepthCameraConfig):
        super().__init__(config)
        self.config = config
        frame = np.load(config.depth_file)
        if frame.ndim == 2:
            frame = frame[..., None]
        if frame.ndim != 3 or frame.shape[2] != 1:
            raise ValueError(f"{config.depth_file}: depth frame must be (H, W) or (H, W, 1), got {frame.shape}")
        if config.height not in (None, frame.shape[0]) or config.width not in (None, frame.shape[1]):
            raise ValueError(
                f"{config.depth_file}: frame is {frame.shape[1]}x{frame.shape[0]}, config says "
                f"{config.width}x{config.height}"
            )
        self.height, self.width = frame.shape[:2]
        self.fps = config.fps
        self._frame = frame
        self.latest_depth_frame: np.ndarray | None = None
        self.latest_timestamp: float | None = None
        self._stop = threading.Event()
        self._stalled = threading.Event()
        self._new = threading.Event()
        self._thread: threading.Thread | None = None

    def __str__(self) -> str:
        return f"ReplayDepthCamera({self.config.depth_file})"

    @property
    def is_connected(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @staticmethod
    def find_cameras() -> list[dict]:
        return []

    def connect(self, warmup: bool = True) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name=str(self), daemon=True)
        self._thread.start()
        if not self._new.wait(2.0):
            raise TimeoutError(f"{self}: no frame within 2 s of connecting")

    def _loop(self) -> None:
        period, t0 = 1.0 / self.fps, time.perf_counter()
        while not self._stop.wait(period):
            if self.config.stall_after_s is not None and time.perf_counter() - t0 > self.config.stall_after_s:
                self._stalled.set()
            if not self._stalled.is_set():
                self.latest_depth_frame, self.latest_timestamp = self._frame, time.perf_counter()
                self._new.set()

    def stall(self) -> None:
        """Stop publishing frames (the last one stays readable, with its old timestamp)."""
        self._stalled.set()

    def read(self, color_mode=None) -> np.ndarray:
        raise RuntimeError(f"{self} is a depth-only camera: use read_depth()")

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        raise RuntimeError(f"{self} is a depth-only camera: use async_read_depth()")

    def read_depth(self, timeout_ms: int = 0) -> np.ndarray:
        return self.async_read_depth(timeout_ms or 1000)

    def async_read_depth(self, timeout_ms: float = 200) -> np.ndarray:
        self._new.clear()
        if not self._new.wait(timeout_ms / 1000):
            raise TimeoutError(f"{self}: no new depth frame within {timeout_ms} ms")
        return self.latest_depth_frame

    def read_latest_depth(self, max_age_ms: int = 500) -> np.ndarray:
        if self.latest_depth_frame is None:
            raise RuntimeError(f"{self} has not captured any frames yet")
        age_ms = (time.perf_counter() - self.latest_timestamp) * 1e3
        if age_ms > max_age_ms:
            raise TimeoutError(f"{self} latest frame is too old: {age_ms:.1f} ms (max allowed: {max_age_ms} ms)")
        return self.latest_depth_frame

    def disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None


class MujocoDepthRenderer:
    """Depth frames of a MuJoCo camera as a depth sensor delivers them: `(H, W, 1)` uint16 in `depth_scale` units,
    0 where nothing returns, with the matching OpenCV-convention `CameraCalibration`."""

    def __init__(self, model, camera: str, height: int = 480, width: int = 640, depth_scale: float = 0.001):
        import mujoco

        self.model, self.camera, self.depth_scale = model, camera, depth_scale
        self.height, self.width = height, width
        self._renderer = mujoco.Renderer(model, height, width)
        self._renderer.enable_depth_rendering()
        self._far = model.vis.map.zfar * model.stat.extent * 0.99

    def render(self, data) -> np.ndarray:
        self._renderer.update_scene(data, camera=self.camera)
        depth_m = self._renderer.render()
        depth = np.where(depth_m >= self._far, 0, np.round(depth_m / self.depth_scale))
        return depth.clip(0, np.iinfo(np.uint16).max).astype(np.uint16)[..., None]

    def calibration(self, data) -> CameraCalibration:
        cam = self.model.camera(self.camera)
        # MuJoCo cameras look along −z with y up; OpenCV's optical frame looks along +z with y down.
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[cam.id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = data.cam_xpos[cam.id]
        f = 0.5 * self.height / np.tan(np.deg2rad(self.model.cam_fovy[cam.id]) / 2)
        return CameraCalibration(
            fx=f,
            fy=f,
            cx=self.width / 2 - 0.5,
            cy=self.height / 2 - 0.5,
            T_base_camera=T.tolist(),
            depth_scale=self.depth_scale,
        )

    def close(self) -> None:
        self._renderer.close()


def render_depth_frame(
    cuboids: np.ndarray,
    cylinders: np.ndarray,
    q: np.ndarray,
    camera_position: np.ndarray = (2.0, 0.0, 0.8),
    look_at: np.ndarray = (0.5, 0.0, 0.35),
    fovy_deg: float = 58.0,
    height: int = 480,
    width: int = 640,
) -> tuple[np.ndarray, CameraCalibration]:
    """One depth frame `(H, W, 1)` uint16 (mm) of the scene with the robot at `q`, and its calibration."""
    import mujoco

    from lerobot_avoid_everything.sim.model import DEPTH_CAMERA, scene_model
    from lerobot_avoid_everything.sim.model import look_at as aim

    model, _ = scene_model(np.asarray(cuboids), np.asarray(cylinders))
    cam = model.camera(DEPTH_CAMERA)
    cam.pos[:] = camera_position
    model.cam_fovy[cam.id] = fovy_deg
    aim(model, DEPTH_CAMERA, np.asarray(look_at, dtype=np.float64))
    data = mujoco.MjData(model)
    data.qpos[:7] = q
    mujoco.mj_forward(model, data)
    renderer = MujocoDepthRenderer(model, DEPTH_CAMERA, height, width)
    try:
        return renderer.render(data), renderer.calibration(data)
    finally:
        renderer.close()
