"""Leaving the margin: the expert's way out for a start that lies inside its collision margin but in no contact.

DAgger asks the expert for a demonstration from every state leading up to a policy's collision (appendix H),
and those states are by construction near obstacles: inside the conservative expert's 2 cm, often inside the
default 5 mm. Such a start is first moved out of the margin by ascending the sphere model's clearance to the
scene in joint space (a soft minimum over the spheres, so that two walls at once pull the arm along the gap
rather than against one of them), then planned from as any other. A goal inside the margin (a target whose every
collision-free IK solution is near an obstacle, as in tight cubbies) is the mirror case: the way out of the margin
from the goal, reversed, ends the trajectory. The trajectory's contract, checked on its final samples by
`trajectory_check`: no state closer to the scene than the start, or than the goal on the way in, and between
leaving the margin and entering it again every state and segment keeps the margin.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from lerobot_avoid_everything.collision.batched import scene_clearance, sphere_clearances

# The start's clearance is the floor up to this slack (m): the compiled checker and the torch path compute the
# same distances in a different order of operations.
FLOOR_SLACK = 1e-6
_STEPS = (0.04, 0.02, 0.01, 0.005, 0.0025)  # rad (max over joints), tried in turn for each ascent step
_SOFTMIN_TEMPERATURE = 0.003  # m
_MAX_ITERATIONS = 200
_JUMP_RADII = (0.05, 0.1, 0.2, 0.4)  # rad, boxes around a stalled ascent searched for a way out
_JUMP_SAMPLES = 256
_JUMP_GAIN = 0.002  # m of clearance a jump must gain


def clearance(q: np.ndarray, cuboids: np.ndarray, cylinders: np.ndarray) -> np.ndarray:
    """Scene-set clearance (m, float64, exact below the torch path's threshold) of configurations `(N, 7)`."""
    qs = torch.as_tensor(np.atleast_2d(q), dtype=torch.float64)
    cub = torch.as_tensor(cuboids, dtype=torch.float64).expand(len(qs), -1, -1)
    cyl = torch.as_tensor(cylinders, dtype=torch.float64).expand(len(qs), -1, -1)
    with torch.no_grad():
        return scene_clearance(qs, cub, cyl).numpy()


def _soft_clearance_and_gradient(q: np.ndarray, cuboids: torch.Tensor, cylinders: torch.Tensor):
    qt = torch.as_tensor(q, dtype=torch.float64)[None].requires_grad_(True)
    c = sphere_clearances(qt, cuboids, cylinders)[0]
    c = c[torch.isfinite(c)]
    soft = -_SOFTMIN_TEMPERATURE * torch.logsumexp(-c / _SOFTMIN_TEMPERATURE, dim=0)
    (grad,) = torch.autograd.grad(soft, qt)
    return float(soft.detach()), float(c.detach().min()), grad[0].numpy()


def escape_path(
    checker,
    start: np.ndarray,
    target: float,
    lower: np.ndarray,
    upper: np.ndarray,
    resolution: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray | None, object | None, str]:
    """Waypoints `(K, 7)` from `start` to a configuration at least `target` (m) clear of the scene, `checker` at
    the start's clearance (the floor that every segment keeps, for `trajectory_check`), and the reason.

    `checker` as `PlannerCollisionChecker` (its scene, `margin`, `with_margin`); every segment is checked at
    the start's clearance (self-collision included), every waypoint stays in `[lower, upper]` (rad). Where the
    ascent stalls (a local maximum below `target`), a straight jump to a random nearby configuration with more
    clearance is sought instead, and the ascent goes on from there; failing both: `(None, None, "escape_stuck")`.
    """
    cuboids, cylinders = checker.scene
    cub, cyl = (
        torch.as_tensor(cuboids, dtype=torch.float64)[None],
        torch.as_tensor(cylinders, dtype=torch.float64)[None],
    )
    q = np.asarray(start, dtype=np.float64)
    path = [q]
    soft, hard, grad = _soft_clearance_and_gradient(q, cub, cyl)
    floor = hard - FLOOR_SLACK  # the start's clearance
    at_floor = checker.with_margin(max(floor, 0.0))
    for _ in range(_MAX_ITERATIONS):
        if hard >= target:
            return _straighten(np.array(path), at_floor, resolution), at_floor, "ok"
        scale = np.abs(grad).max()
        if not scale > 0:
            break
        for step in _STEPS:
            q_new = np.clip(q + step * grad / scale, lower, upper)
            soft_new, hard_new, grad_new = _soft_clearance_and_gradient(q_new, cub, cyl)
            if soft_new > soft and hard_new >= floor and at_floor.motion_valid(q, q_new, resolution):
                q, soft, hard, grad = q_new, soft_new, hard_new, grad_new
                path.append(q)
                break
        else:
            jump = _jump(
                checker.with_margin(min(target, hard + _JUMP_GAIN)), at_floor, q, lower, upper, resolution, rng
            )
            if jump is None:
                break
            q = jump
            path.append(q)
            soft, hard, grad = _soft_clearance_and_gradient(q, cub, cyl)
    return None, None, "escape_stuck"


def _jump(clear, at_floor, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, resolution: float, rng):
    """The nearest of random configurations around `q` (growing boxes) that `clear` accepts and that a segment
    valid for `at_floor` reaches from `q`, or None."""
    for radius in _JUMP_RADII:
        candidates = np.clip(q + rng.uniform(-radius, radius, (_JUMP_SAMPLES, len(q))), lower, upper)
        candidates = candidates[clear.valid_batch(candidates)]
        for c in candidates[np.argsort(np.abs(candidates - q).max(axis=1))]:
            if at_floor.motion_valid(q, c, resolution):
                return c
    return None


def _straighten(path: np.ndarray, checker, resolution: float) -> np.ndarray:
    """Greedy shortcuts: from each kept waypoint, the farthest later one reachable by a valid straight segment."""
    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not checker.motion_valid(path[i], path[j], resolution):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


def trajectory_check(checker, start_floor, goal_floor, resolution: float) -> Callable[[np.ndarray], bool]:
    """The escapes' contract on a sampled trajectory `(T, 7)`: between the first and the last state valid for
    `checker` (the margin), every state and segment valid for `checker`; before the first, every state and segment
    valid for `start_floor` (the start's clearance), after the last for `goal_floor` (the goal's). A floor of None:
    that end keeps the margin."""

    def valid(traj: np.ndarray) -> bool:
        at_margin = checker.valid_batch(traj)
        if not at_margin.any():
            return False
        first = int(np.argmax(at_margin)) if start_floor is not None else 0
        last = len(traj) - 1 - int(np.argmax(at_margin[::-1])) if goal_floor is not None else len(traj) - 1
        for k in range(len(traj)):
            c = start_floor if k < first else goal_floor if k > last else checker
            if not (at_margin[k] if c is checker else c.is_valid(traj[k])):
                return False
        for k in range(len(traj) - 1):
            c = start_floor if k < first else goal_floor if k >= last else checker
            if not c.motion_valid(traj[k], traj[k + 1], resolution):
                return False
        return True

    return valid
