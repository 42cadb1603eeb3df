"""Depth frames to the policy's obstacle cloud, and the camera calibration that makes that possible.

Owns: pinhole intrinsics and the eye-to-hand extrinsic (`CameraCalibration`, stored as JSON), back-projection
of a depth frame into the base frame, the cloud pipeline of the real robot (`CloudBuilder`: workspace crop,
robot self-filter by the collision spheres at the current configuration, downsampling to the policy's 4,096
points) and a rigid-transform fit for calibrating the camera from point correspondences.

Camera frames follow OpenCV: x right, y down, z forward (what RealSense and most drivers deliver). Depth frames
are `(H, W)` or `(H, W, 1)` integer device units (`depth_scale` metres each; RealSense: 1 mm) or float metres.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class CameraCalibration:
    """Intrinsics (pixels) and `T_base_camera` (4x4, the camera's optical frame in the robot base frame)."""

    fx: float
    fy: float
    cx: float
    cy: float
    T_base_camera: list[list[float]] = field(default_factory=lambda: np.eye(4).tolist())
    depth_scale: float = 0.001  # metres per depth unit
    min_depth: float = 0.1  # m; nearer readings are sensor noise
    max_depth: float = 3.0  # m

    def __post_init__(self):
        T = np.asarray(self.T_base_camera, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_base_camera must be 4x4, got shape {T.shape}")
        R = T[:3, :3]
        if (
            not np.allclose(R @ R.T, np.eye(3), atol=1e-4)
            or np.linalg.det(R) < 0
            or not np.allclose(T[3], [0, 0, 0, 1])
        ):
            raise ValueError(f"T_base_camera must be a rigid transform (orthonormal rotation, last row 0 0 0 1): {T}")
        for name in ("fx", "fy", "depth_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.min_depth < self.max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {self.min_depth}, {self.max_depth}")


def load_calibrations(path: str | Path) -> dict[str, CameraCalibration]:
    """`{camera name: CameraCalibration}` from a JSON file written by `save_calibrations`."""
    raw = json.loads(Path(path).read_text())
    return {name: CameraCalibration(**entry) for name, entry in raw.items()}


def save_calibrations(path: str | Path, calibrations: dict[str, CameraCalibration]) -> None:
    Path(path).write_text(json.dumps({n: asdict(c) for n, c in calibrations.items()}, indent=2))


def depth_to_points_base(depth: np.ndarray, calib: CameraCalibration, stride: int = 1) -> np.ndarray:
    """Valid pixels of one depth frame as `(N, 3)` float32 points in the base frame (every `stride`-th pixel)."""
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise ValueError(f"depth frame must be (H, W) or (H, W, 1), got shape {depth.shape}")
    d = depth[::stride, ::stride]
    d = d.astype(np.float32) * np.float32(calib.depth_scale) if np.issubdtype(d.dtype, np.integer) else d
    v, u = np.nonzero((d > calib.min_depth) & (d < calib.max_depth))
    z = d[v, u]
    u = (u * stride).astype(np.float32)
    v = (v * stride).astype(np.float32)
    points_camera = np.stack([(u - calib.cx) / calib.fx * z, (v - calib.cy) / calib.fy * z, z], axis=1)
    T = np.asarray(calib.T_base_camera, dtype=np.float32)
    return (points_camera @ T[:3, :3].T + T[:3, 3]).astype(np.float32, copy=False)


@dataclass
class CloudBuilder:
    """The real robot's obstacle cloud: every camera's depth in the base frame, cropped to the workspace, the
    robot's own points removed (within `robot_margin` of its collision spheres at `q`), `num_points` kept."""

    calibrations: dict[str, CameraCalibration]
    num_points: int = 4096
    workspace_min: tuple[float, float, float] = (-1.0, -1.0, -0.05)
    workspace_max: tuple[float, float, float] = (1.5, 1.0, 1.5)
    robot_margin: float = 0.03  # m, covers calibration error and the spheres' fit
    pixel_stride: int = 2  # 640x480 -> 76,800 rays: plenty for 4,096 points, 4x less work
    # Candidates kept before the robot filter (the filter is the per-point costly step).
    candidates: int = 16384
    seed: int = 0

    def __post_init__(self):
        if not self.calibrations:
            raise ValueError("CloudBuilder needs at least one camera calibration")
        if np.any(np.asarray(self.workspace_min) >= np.asarray(self.workspace_max)):
            raise ValueError(f"workspace_min {self.workspace_min} must be below workspace_max {self.workspace_max}")
        self._rng = np.random.default_rng(self.seed)

    def __call__(self, depth_frames: dict[str, np.ndarray], q: np.ndarray) -> np.ndarray:
        """`(num_points, 3)` float32 obstacle points in the base frame."""
        from lerobot_avoid_everything.sim.depth import downsample

        missing = sorted(set(self.calibrations) - set(depth_frames))
        if missing:
            raise KeyError(f"no depth frame for calibrated camera(s) {missing}; got {sorted(depth_frames)}")
        points = np.concatenate(
            [depth_to_points_base(depth_frames[n], c, self.pixel_stride) for n, c in self.calibrations.items()]
        )
        lo, hi = np.asarray(self.workspace_min, np.float32), np.asarray(self.workspace_max, np.float32)
        points = points[np.all((points > lo) & (points < hi), axis=1)]
        if len(points) > self.candidates:
            points = points[self._rng.choice(len(points), self.candidates, replace=False)]
        points = points[~self.robot_mask(points, q)]
        if len(points) == 0:
            raise RuntimeError(
                "no obstacle point left after cropping to the workspace and removing the robot: check the "
                f"camera calibration and workspace bounds {self.workspace_min}..{self.workspace_max}"
            )
        return downsample(points, self.num_points, self._rng).astype(np.float32, copy=False)

    def robot_mask(self, points: np.ndarray, q: np.ndarray) -> np.ndarray:
        """True for points within `robot_margin` of a collision sphere of the robot at configuration `q`."""
        from lerobot_avoid_everything.collision.fast import sphere_centers_numpy
        from lerobot_avoid_everything.robot.spheres import sphere_model

        # The self set: a few dozen spheres where the scene set has over a thousand; `robot_margin` (calibration
        # error) is far larger than their difference in fit.
        centers = sphere_centers_numpy(np.asarray(q, dtype=np.float64), "self").astype(np.float32)
        radii = sphere_model().self_set.radii.astype(np.float32) + np.float32(self.robot_margin)
        # |p - c|² < r² as one (N, S) GEMM: ~10x faster than a loop over the spheres.
        d2 = (points * points).sum(1, keepdims=True) - 2 * points @ centers.T + (centers * centers).sum(1)
        return np.any(d2 < radii * radii, axis=1)


def fit_rigid_transform(points_a: np.ndarray, points_b: np.ndarray) -> tuple[np.ndarray, float]:
    """`T_b_a` (4x4) minimising ||T_b_a · a - b|| over corresponding points (Kabsch), and the RMS residual (m).

    Calibration: touch (or mark) ≥ 3 non-collinear points seen by the camera, take their camera-frame positions
    as `points_a` and the gripper's base-frame positions from forward kinematics as `points_b`; the result is
    `T_base_camera`.
    """
    a, b = np.asarray(points_a, dtype=np.float64), np.asarray(points_b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"need two (N, 3) arrays of corresponding points, got {a.shape} and {b.shape}")
    if len(a) < 3 or np.linalg.matrix_rank(a - a.mean(0)) < 2:
        raise ValueError("need at least 3 non-collinear correspondences")
    ca, cb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cb - R @ ca
    residual = float(np.sqrt(np.mean(np.sum((a @ R.T + T[:3, 3] - b) ** 2, axis=1))))
    return T, residual
