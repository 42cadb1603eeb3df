"""The env's depth camera as geometry: its randomised poses, and a cheap model of what it sees of the primitives.

The simulated camera (`sim.depth`, appendix B) renders 640x480 depth, drops the robot and the background, and keeps
a uniform subset of the obstacle pixels. Rendering costs ~30 ms a frame here, too slow inside a training step, so
training on camera-like clouds uses this model of it instead (`sample_camera_view`):

- the same camera: the default pose (`default_camera_pose`, the pose `sim.model` gives it) and the env's
  randomisation (`randomized_camera_pose`, which `sim.depth.randomize_camera` applies to the MuJoCo camera);
- rays through uniformly random points of its image, each kept where it first meets a primitive (a slab test per
  box, a quadric and slab test per cylinder): the env keeps a uniform subset of the obstacle pixels, so these
  points have its density on every surface (|cos incidence| / distance²), and only what is in view and in front.

It does not model the robot's occlusion of the scene, nor depth noise. `benchmarks/bench_clouds.py` checks it
against the rendered camera on the same scenes and poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from lerobot_avoid_everything._validation import check_tensor
from lerobot_avoid_everything.geometry.sampling import sample_scene_surface
from lerobot_avoid_everything.geometry.scene import check_scene, cuboid_mask, cylinder_mask, used_rows
from lerobot_avoid_everything.geometry.transforms import quaternion_to_matrix

DEPTH_CAMERA_POSITION = (2.0, 0.0, 0.8)  # m, base frame: in front of the robot, facing it
DEPTH_CAMERA_TARGET = (0.5, 0.0, 0.35)  # m: the workspace in front of the robot
DEPTH_CAMERA_FOVY_DEG = 58.0
DEPTH_IMAGE_SHAPE = (480, 640)  # height, width
DEPTH_CLOUD_POINTS = 4096  # the env's cloud: a uniform subset of the obstacle pixels
_RAYS_PER_CHUNK = 4096  # bounds the (B, chunk, primitives, 3) ray-test tensors
# Rays cast per point asked for: most miss every primitive (the background beyond the 2 x 2 m floor): about half
# of a cubby camera's and 70 % of a tabletop one's (benchmarks/RESULTS.md, "clouds").
_RAYS_PER_POINT = 4


@dataclass(frozen=True)
class CameraRandomization:
    """Per episode: rotate the camera by up to `max_yaw_deg` about the world z axis and `max_tilt_deg` about its
    own x axis, around a pivot `pivot_distance_m` in front of it, and shift it by up to `max_shift_m` along the
    world y and z axes (appendix B)."""

    max_yaw_deg: float = 30.0
    max_tilt_deg: float = 10.0
    max_shift_m: float = 0.25
    pivot_distance_m: float = 1.0


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def look_at_rotation(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """`R_base_camera (3, 3)` of a camera at `position` looking at `target`, y up (MuJoCo cameras look along −z):
    columns are the camera's x, y, z axes in the base frame."""
    forward = np.asarray(target, dtype=np.float64) - np.asarray(position, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(right, forward), -forward], axis=1)


def default_camera_pose() -> tuple[np.ndarray, np.ndarray]:
    """`(position (3,), R_base_camera (3, 3))` of the env's depth camera before randomisation."""
    return np.array(DEPTH_CAMERA_POSITION), look_at_rotation(DEPTH_CAMERA_POSITION, DEPTH_CAMERA_TARGET)


def randomized_camera_pose(
    position: np.ndarray,
    R_base_camera: np.ndarray,
    rng: np.random.Generator,
    spec: CameraRandomization | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One draw of the env's camera randomisation around `(position, R_base_camera)` (see `CameraRandomization`);
    consumes `rng` exactly as the env does (yaw, tilt, then the two shifts)."""
    spec = spec or CameraRandomization()
    position = np.asarray(position, dtype=np.float64)
    pivot = position + spec.pivot_distance_m * -R_base_camera[:, 2]
    yaw = np.deg2rad(rng.uniform(-spec.max_yaw_deg, spec.max_yaw_deg))
    tilt = np.deg2rad(rng.uniform(-spec.max_tilt_deg, spec.max_tilt_deg))
    Rz = _axis_rotation(np.array([0.0, 0.0, 1.0]), yaw)
    R = Rz @ R_base_camera @ _axis_rotation(np.array([1.0, 0.0, 0.0]), tilt)
    pos = pivot + Rz @ (position - pivot)
    pos[1:] += rng.uniform(-spec.max_shift_m, spec.max_shift_m, 2)
    return pos, R


def random_camera_poses(
    batch: int, rng: np.random.Generator, spec: CameraRandomization | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """`batch` independent draws of the env's randomised camera: `(positions (B, 3), R_base_camera (B, 3, 3))`."""
    poses = [randomized_camera_pose(*default_camera_pose(), rng, spec) for _ in range(batch)]
    return np.stack([p for p, _ in poses]), np.stack([R for _, R in poses])


def _safe(d: torch.Tensor) -> torch.Tensor:
    """`d` kept away from 0 with its sign, so slab tests divide by it (a ray parallel to a slab gets ±huge t)."""
    return torch.where(d >= 0, d.clamp_min(1e-12), d.clamp_max(-1e-12))


def _box_entry(o: torch.Tensor, d: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """Ray parameter t >= 0 at which `o + t d` enters each box (0 from inside, inf where it misses), box frame."""
    t1, t2 = (-half - o) / _safe(d), (half - o) / _safe(d)
    near = torch.minimum(t1, t2).amax(-1)
    far = torch.maximum(t1, t2).amin(-1)
    hit = (near <= far) & (far >= 0)
    return torch.where(hit, near.clamp_min(0.0), torch.full_like(near, math.inf))


def _cylinder_entry(o: torch.Tensor, d: torch.Tensor, r: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """Ray parameter t >= 0 at which `o + t d` enters each z-axis cylinder (inf where it misses), its own frame."""
    a = (d[..., :2] ** 2).sum(-1).clamp_min(1e-18)
    b = 2.0 * (o[..., :2] * d[..., :2]).sum(-1)
    c = (o[..., :2] ** 2).sum(-1) - r**2
    disc = b**2 - 4.0 * a * c
    root = disc.clamp_min(0.0).sqrt()
    t0, t1 = (-b - root) / (2.0 * a), (-b + root) / (2.0 * a)
    z1, z2 = (-0.5 * h - o[..., 2]) / _safe(d[..., 2]), (0.5 * h - o[..., 2]) / _safe(d[..., 2])
    near = torch.maximum(t0, torch.minimum(z1, z2))
    far = torch.minimum(t1, torch.maximum(z1, z2))
    hit = (disc >= 0) & (near <= far) & (far >= 0)
    return torch.where(hit, near.clamp_min(0.0), torch.full_like(near, math.inf))


def first_hits(
    origins: torch.Tensor, directions: torch.Tensor, cuboids: torch.Tensor, cylinders: torch.Tensor
) -> torch.Tensor:
    """Distance along each ray to the first primitive it meets: origins `(B, 3)`, unit directions `(B, R, 3)` and
    the scene `(B, K, 10)`, `(B, M, 9)` -> `(B, R)`, inf where it meets none. Padding rows are never met."""
    check_scene(cuboids, cylinders, batch=origins.shape[0])
    cuboids, cylinders = cuboids.to(directions.dtype), cylinders.to(directions.dtype)
    # Only the columns some scene uses: batches pad every scene to the contract's 40 boxes and 16 cylinders.
    cuboids, cylinders = used_rows(cuboids, cuboid_mask(cuboids)), used_rows(cylinders, cylinder_mask(cylinders))
    # Per primitive, once: its mask, rotation and the ray origin in its frame; then the rays, chunk by chunk.
    frames = []
    for box, rows, mask in ((True, cuboids, cuboid_mask(cuboids)), (False, cylinders, cylinder_mask(cylinders))):
        if rows.shape[1]:
            R = quaternion_to_matrix(rows[..., 3:7])  # (B, P, 3, 3)
            o = ((origins[:, None] - rows[..., :3])[..., None, :] @ R)[..., 0, :]  # (B, P, 3), each row's frame
            frames.append((box, rows, mask, R, o))
    hits = []
    for chunk in directions.split(_RAYS_PER_CHUNK, dim=1):
        nearest = torch.full(chunk.shape[:2], math.inf, dtype=chunk.dtype, device=chunk.device)
        for box, rows, mask, R, o in frames:
            d = torch.einsum("bnj,bpjk->bnpk", chunk, R)  # (B, n, P, 3)
            if box:
                t = _box_entry(o[:, None], d, 0.5 * rows[:, None, :, 7:10])
            else:
                t = _cylinder_entry(o[:, None], d, rows[:, None, :, 7], rows[:, None, :, 8])
            t = torch.where(mask[:, None], t, torch.full_like(t, math.inf))
            nearest = torch.minimum(nearest, t.amin(-1))
        hits.append(nearest)
    return torch.cat(hits, dim=1)


def pixel_rays(
    R_base_camera: torch.Tensor,
    num_rays: int,
    generator: torch.Generator | None = None,
    fovy_deg: float = DEPTH_CAMERA_FOVY_DEG,
    image_shape: tuple[int, int] = DEPTH_IMAGE_SHAPE,
) -> torch.Tensor:
    """Unit directions `(B, num_rays, 3)`, base frame, through uniformly random points of each camera's image."""
    check_tensor("R_base_camera", R_base_camera, (None, 3, 3))
    B = R_base_camera.shape[0]
    tan_y = math.tan(math.radians(fovy_deg) / 2)
    tan_x = tan_y * image_shape[1] / image_shape[0]
    u = torch.rand(B, num_rays, 2, generator=generator, device=R_base_camera.device, dtype=R_base_camera.dtype)
    x, y = (2 * u[..., 0] - 1) * tan_x, (2 * u[..., 1] - 1) * tan_y
    d_camera = torch.stack([x, y, -torch.ones_like(x)], dim=-1)  # MuJoCo cameras look along their −z
    d = d_camera @ R_base_camera.transpose(-1, -2)
    return d / d.norm(dim=-1, keepdim=True)


def sample_camera_view(
    cuboids: torch.Tensor,
    cylinders: torch.Tensor,
    num_points: int,
    camera_positions: torch.Tensor,
    R_base_camera: torch.Tensor,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """`num_points` points of each scene as the depth camera at `(camera_positions (B, 3), R_base_camera (B, 3, 3))`
    sees it: `(B, K, 10)`, `(B, M, 9)` -> `(B, num_points, 3)`, base frame.

    A scene with fewer hits than `num_points` repeats them, as the env does when the camera shows few points; a
    scene the camera shows nothing of gets samples of its whole surface (a training cloud must not be empty).
    """
    check_tensor("camera_positions", camera_positions, (None, 3))
    if num_points < 1:
        raise ValueError(f"`num_points` must be >= 1, got {num_points}")
    directions = pixel_rays(R_base_camera, math.ceil(_RAYS_PER_POINT * num_points), generator)
    t = first_hits(camera_positions, directions, cuboids, cylinders)
    hit = torch.isfinite(t)
    # Hits first, in the rays' (random) order; a row short of hits repeats its own.
    order = torch.argsort((~hit).to(torch.int8), dim=1, stable=True)
    count = hit.sum(1, keepdim=True)
    j = torch.arange(num_points, device=t.device)[None]
    order = order.gather(1, torch.where(j < count, j, j % count.clamp_min(1)))
    points = camera_positions[:, None] + t.gather(1, order)[..., None] * directions.gather(
        1, order[..., None].expand(-1, -1, 3)
    )
    if bool((count == 0).any()):
        blind = (count[:, 0] == 0).nonzero()[:, 0]
        points[blind] = sample_scene_surface(cuboids[blind], cylinders[blind], num_points, generator)
    return points


def random_camera_views(
    cuboids: torch.Tensor, cylinders: torch.Tensor, num_points: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """`num_points` points of each scene as seen by its own draw of the env's randomised camera:
    `(B, K, 10)`, `(B, M, 9)` -> `(B, num_points, 3)`, base frame (`random_camera_poses`, `sample_camera_view`)."""
    seed = int(torch.randint(0, 2**62, (1,), generator=generator, device=cuboids.device))
    positions, rotations = random_camera_poses(len(cuboids), np.random.default_rng(seed))
    return sample_camera_view(
        cuboids,
        cylinders,
        num_points,
        torch.as_tensor(positions, dtype=cuboids.dtype, device=cuboids.device),
        torch.as_tensor(rotations, dtype=cuboids.dtype, device=cuboids.device),
        generator,
    )
