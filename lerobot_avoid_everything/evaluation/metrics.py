"""Judging a rollout: the paper's metrics (shared/reference/FACTS.md §7) from the executed configurations.

`judge_trajectory(problem, qs)` takes the configurations the arm actually went through (`(T+1, 7)`, start
first) and the problem (true scene, target) and returns an `EpisodeMetrics`. Two success definitions:
- Avoid Everything (70-step protocol): the gripper reaches the target (`task.is_reached`: 1 cm, 15°) at some step with no
  collision (sphere model) up to that step;
- MπNets (strict): reached at the final step, and no mesh collision (MuJoCo contacts of the collision meshes),
  no self-collision and no joint-limit violation at any step.
Collisions are checked on both models per step; their per-step agreement is reported.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from lerobot_avoid_everything.collision.mujoco_validation import MeshCollisions
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.task import is_reached, pose_errors

JOINT_LIMIT_TOLERANCE = 1e-3  # rad: position control overshoots the stops by a hair
# A collision is with geometry the camera showed when a colliding sphere's surface comes this close to a point of
# the cloud the policy was given (the guard keeps `collision.guard.CLOUD_MARGIN_M` from every point).
SEEN_WITHIN_M = 0.01


@dataclass
class EpisodeMetrics:
    family: str
    problem_type: str
    steps: int
    reached: bool  # at some step
    reached_step: int | None
    success: bool  # Avoid Everything's definition
    strict_success: bool  # MπNets' definition
    sphere_collision: bool
    mesh_collision: bool
    collision_agreement: float  # fraction of steps where both models agree
    self_collision: bool
    joint_limit_violation: bool
    position_error_cm: float  # final step
    orientation_error_deg: float  # final step
    path_length_rad: float
    seconds_per_step: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def judge_trajectory(
    cuboids: np.ndarray,
    cylinders: np.ndarray,
    target: np.ndarray,
    qs: np.ndarray,
    family: str = "",
    problem_type: str = "",
    seconds_per_step: float | None = None,
) -> EpisodeMetrics:
    """Metrics of the executed configurations `qs (T+1, 7)` (start first) on the true scene."""
    from lerobot_avoid_everything.collision.batched import scene_collision, self_collision

    qs = np.asarray(qs, dtype=np.float64)
    if qs.ndim != 2 or qs.shape[1] != C.DOF or len(qs) < 1:
        raise ValueError(f"`qs` must have shape (T+1, 7), got {qs.shape}")
    q_t = torch.as_tensor(qs)
    cub = torch.as_tensor(np.asarray(cuboids, dtype=np.float64))[None].expand(len(qs), -1, -1)
    cyl = torch.as_tensor(np.asarray(cylinders, dtype=np.float64))[None].expand(len(qs), -1, -1)
    sphere_hit = scene_collision(q_t, cub, cyl).numpy()
    mesh = MeshCollisions(cuboids, cylinders)
    mesh_hit = np.array([mesh.penetration(q) > 0.0 for q in qs])
    self_hit = self_collision(q_t).numpy()
    limits = ~C.within_limits(q_t, JOINT_LIMIT_TOLERANCE).numpy()
    pos, ori = pose_errors(qs, np.asarray(target, dtype=np.float64))
    reached = is_reached(pos, ori)
    reached[0] = False  # the start does not count as reaching
    reached_step = int(np.argmax(reached)) if reached.any() else None
    success = reached_step is not None and not sphere_hit[: reached_step + 1].any()
    strict = bool(reached[-1] and not mesh_hit.any() and not self_hit.any() and not limits.any())
    return EpisodeMetrics(
        family=family,
        problem_type=problem_type,
        steps=len(qs) - 1,
        reached=reached_step is not None,
        reached_step=reached_step,
        success=bool(success),
        strict_success=strict,
        sphere_collision=bool(sphere_hit.any()),
        mesh_collision=bool(mesh_hit.any()),
        collision_agreement=float((sphere_hit == mesh_hit).mean()),
        self_collision=bool(self_hit.any()),
        joint_limit_violation=bool(limits.any()),
        position_error_cm=float(pos[-1] * 100),
        orientation_error_deg=float(ori[-1]),
        path_length_rad=float(np.linalg.norm(np.diff(qs, axis=0), axis=1).sum()),
        seconds_per_step=seconds_per_step,
    )


def summarize(episodes: list[EpisodeMetrics]) -> dict:
    """Rates (%) and means over episodes; `collision_among_reached` is the paper's "collision rate among
    reaching successes" (sphere model)."""
    if not episodes:
        return {"n": 0}
    e = episodes

    def pct(flags) -> float:
        flags = list(flags)
        return 100.0 * float(np.mean(flags)) if flags else float("nan")

    reached = [x for x in e if x.reached]
    times = [x.seconds_per_step for x in e if x.seconds_per_step is not None]
    return {
        "n": len(e),
        "success_pct": pct(x.success for x in e),
        "strict_success_pct": pct(x.strict_success for x in e),
        "reached_pct": pct(x.reached for x in e),
        "sphere_collision_pct": pct(x.sphere_collision for x in e),
        "mesh_collision_pct": pct(x.mesh_collision for x in e),
        "collision_among_reached_pct": pct(x.sphere_collision for x in reached),
        "collision_agreement_pct": 100.0 * float(np.mean([x.collision_agreement for x in e])),
        "self_collision_pct": pct(x.self_collision for x in e),
        "joint_limit_violation_pct": pct(x.joint_limit_violation for x in e),
        "position_error_cm": float(np.mean([x.position_error_cm for x in e])),
        "orientation_error_deg": float(np.mean([x.orientation_error_deg for x in e])),
        "path_length_rad": float(np.mean([x.path_length_rad for x in e])),
        "ms_per_step": 1000.0 * float(np.mean(times)) if times else None,
    }


def seen_collisions(
    cuboids: np.ndarray, cylinders: np.ndarray, qs: np.ndarray, cloud: np.ndarray | None
) -> tuple[bool, bool]:
    """`(seen, unseen)`: whether the executed configurations `qs (T+1, 7)` collide (sphere model, true scene)
    with geometry the obstacle `cloud (N, 3)` shows (a colliding sphere within `SEEN_WITHIN_M` of a cloud point)
    and whether some colliding step touches only geometry it does not show. Without a cloud every collision is
    unseen."""
    from scipy.spatial import cKDTree

    from lerobot_avoid_everything.collision.batched import sphere_clearances
    from lerobot_avoid_everything.robot.spheres import sphere_centers, sphere_tensors

    q_t = torch.as_tensor(np.asarray(qs, dtype=np.float64))
    cub = torch.as_tensor(np.asarray(cuboids, dtype=np.float64))[None].expand(len(q_t), -1, -1)
    cyl = torch.as_tensor(np.asarray(cylinders, dtype=np.float64))[None].expand(len(q_t), -1, -1)
    hit = (sphere_clearances(q_t, cub, cyl, exact_below=0.0) < 0.0).numpy()  # (T+1, S)
    steps = np.flatnonzero(hit.any(axis=1))
    if len(steps) == 0:
        return False, False
    points = np.zeros((0, 3)) if cloud is None else np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return False, True
    tree = cKDTree(points)
    _, radii, _ = sphere_tensors("cpu", torch.float64, "scene")
    centers = sphere_centers(q_t[steps], "scene").numpy()
    seen_steps = []
    for k, t in enumerate(steps):
        s = np.flatnonzero(hit[t])
        d, _ = tree.query(centers[k, s], k=1)
        seen_steps.append(bool((d - radii.numpy()[s] < SEEN_WITHIN_M).any()))
    return any(seen_steps), not all(seen_steps)
