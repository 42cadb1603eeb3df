"""The reaching task's definition (shared/reference/FACTS.md §7), below both the sim and the evaluation.

A problem is reached when the `right_gripper` frame is within `REACH_POSITION_M` and `REACH_ORIENTATION_DEG`
of the target pose; a rollout gets `EPISODE_LENGTH` steps. `DEFAULT_FPS` is the expert's timestep for new
datasets only: wherever a dataset exists, its `meta/info.json` says the rate (`dataset_fps`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

REACH_POSITION_M = 0.01
REACH_ORIENTATION_DEG = 15.0
EPISODE_LENGTH = 70  # steps of a rollout (the paper's protocol)
DEFAULT_FPS = 18  # dataset frames per second of new datasets: timestep 1/18 s ≈ the reference's 0.055 s


def pose_errors_batched(q: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """`right_gripper` position error (m) and geodesic orientation error (deg) of `q (B, 7)` against
    `target (B, 7)` (xyz + wxyz), on `q`'s device."""
    from lerobot_avoid_everything.geometry.transforms import quaternion_to_matrix
    from lerobot_avoid_everything.robot.constants import EEF_FRAME
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    T = frame_pose(q, EEF_FRAME)
    pos = (T[:, :3, 3] - target[:, :3]).norm(dim=-1)
    R = quaternion_to_matrix(target[:, 3:])
    cos = ((R.transpose(1, 2) @ T[:, :3, :3]).diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2
    return pos, torch.rad2deg(torch.arccos(cos.clamp(-1.0, 1.0)))


def pose_errors(qs: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and orientation error (deg) per configuration `(T, 7)` against one target `(7,)`."""
    q = torch.as_tensor(np.asarray(qs), dtype=torch.float64)
    tgt = torch.as_tensor(np.asarray(target), dtype=torch.float64)[None].expand(len(q), -1)
    pos, ori = pose_errors_batched(q, tgt)
    return pos.numpy(), ori.numpy()


def is_reached(position_error_m, orientation_error_deg):
    """The task's success test on errors of any shape (numpy, torch or floats)."""
    return (position_error_m < REACH_POSITION_M) & (orientation_error_deg < REACH_ORIENTATION_DEG)


def dataset_fps(root: str | Path) -> int:
    """The frame rate a LeRobotDataset at `root` was recorded at (`meta/info.json`)."""
    path = Path(root) / "meta" / "info.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {root} is not a LeRobotDataset root")
    fps = json.loads(path.read_text()).get("fps")
    if not isinstance(fps, (int, float)) or fps <= 0:
        raise ValueError(f"{path}: `fps` must be a positive number, got {fps!r}")
    return int(fps)


# -- the goal configuration: one rule per consumer, chosen once per problem --------------------------------------
# A target pose has many IK solutions (a median of 21 inside the limits for tabletop targets). Every rollout of a
# fresh problem (env, evaluation, lerobot-eval, the reach loop) hands the policy the one `choose_goal` picks by the
# default rule, once per target, from the start and what the caller observes. A data build records the rule its
# expert planned to (`goal_rule` in the dataset's metadata), the default or `nearest`; ROPE and DAgger roll out
# from a dataset's states with each episode's recorded goal.
GOAL_MARGIN_M = 0.005  # a goal must clear the observed obstacles by the data expert's margin
# q7 values solved for: 31 evenly spaced over its range include the 16 that problem sampling checks targets
# with (`scenes.base.valid_ik`), so a target accepted there always has a candidate here.
GOAL_Q7_SAMPLES = 31
# A candidate's straight joint-space path from the start is checked at states this far apart (rad, max over joints).
GOAL_PATH_STEP_RAD = 0.02
_PATHS_PER_CHECK = 8  # candidates' paths checked per call, nearest first
_GRID = "(q7 on a 31-value grid, inside 95 % of the joint range)"
_CLEAR = f"clear of the observed obstacles by {GOAL_MARGIN_M * 1000:g} mm and free of self-collision"
GOAL_RULES = {
    # What every fresh problem's rollout is handed. Least blocked, not nearest: on the same fresh problems the shipped network
    # alone, handed these goals instead of the nearest, succeeds in 47 % of cubby problems, not 26 %, and 97 % of
    # tabletop ones, not 78 %; the expert solves about as many (benchmarks/RESULTS.md "goal_rules").
    "least_blocked": (
        f"among the IK solutions of the target {_GRID} {_CLEAR}, the one whose straight joint-space path from the"
        f" start has the smallest share of states (every {GOAL_PATH_STEP_RAD:g} rad) that are not,"
        " the nearest the start (Euclidean, rad) among equals; chosen once per problem"
    ),
    # What data for imitation may plan to (the shipped checkpoint's data did). Least-blocked goals make nearly
    # every demonstration a straight line in joint space (median detour 1.00-1.05x; cubby paths planned to the
    # nearest goal go around, 1.25x), and fine-tuning the shipped checkpoint on them adds cubby collisions
    # (44 -> 63 %) where the same fine-tune on nearest-goal data does not (47 %): benchmarks/RESULTS.md
    # "expert_margin". The network is still handed the least-blocked goal at run time.
    "nearest": (
        f"the IK solution of the target {_GRID} nearest the start configuration in joint space (Euclidean, rad)"
        f" among those {_CLEAR}; chosen once per problem"
    ),
}
DEFAULT_GOAL_RULE = "least_blocked"


class NoAdmissibleGoalError(ValueError):
    """A target pose with no IK solution the rule may choose."""


def planning_range_ik(T_base_rightgripper: np.ndarray, num_q7_samples: int) -> np.ndarray:
    """IK solutions `(S, 7)` of one `right_gripper` pose `(4, 4)` inside the planning joint range (95 %), nearest
    the neutral pose first."""
    from lerobot_avoid_everything.robot import constants as C
    from lerobot_avoid_everything.robot.ik import inverse_kinematics

    (solutions,) = inverse_kinematics(np.asarray(T_base_rightgripper)[None], num_q7_samples=num_q7_samples)
    lo, hi = C.joint_range(C.PLANNING_RANGE_FRACTION)
    return solutions[((solutions >= lo) & (solutions <= hi)).all(axis=1)]


def goal_candidates(target_pose: np.ndarray) -> np.ndarray:
    """IK solutions `(S, 7)` of one target pose `(7,)` (xyz + wxyz) inside the planning joint range."""
    from lerobot_avoid_everything.geometry.transforms import pose_to_matrix

    pose = torch.as_tensor(np.asarray(target_pose, dtype=np.float64))
    return planning_range_ik(pose_to_matrix(pose).numpy(), GOAL_Q7_SAMPLES)


def choose_goal(target_pose: np.ndarray, start: np.ndarray, checker, rule: str = DEFAULT_GOAL_RULE) -> np.ndarray:
    """The goal configuration `(7,)` of a problem by `GOAL_RULES[rule]`: by default the nearest solution whose
    straight path from the start is clear where there is one, the least blocked path's otherwise; `"nearest"`, the
    nearest admissible solution. `checker` decides what "clear" means and must hold only what the caller
    observes, at `GOAL_MARGIN_M`: `collision.fast.PlannerCollisionChecker` of the scene's primitives, or
    `collision.occupancy.OccupancyChecker` of an obstacle cloud (`observed_checker` builds either).
    Deterministic: the same inputs give the same goal. `NoAdmissibleGoalError` names the target when no solution
    qualifies."""
    from lerobot_avoid_everything._validation import check_array

    if rule not in GOAL_RULES:
        raise ValueError(f"goal `rule` must be one of {tuple(GOAL_RULES)}, got {rule!r}")
    target_pose = check_array("target_pose", target_pose, (7,))
    start = check_array("start", start, (7,))
    candidates = goal_candidates(target_pose)
    where = f"target pose {np.round(target_pose, 4).tolist()} (xyz + wxyz, base frame)"
    if len(candidates) == 0:
        raise NoAdmissibleGoalError(f"{where} has no IK solution inside 95 % of the joint range: out of reach")
    clear = candidates[np.asarray(checker.valid_batch(candidates), dtype=bool)]
    if len(clear) == 0:
        raise NoAdmissibleGoalError(
            f"{where}: all {len(candidates)} IK solutions collide with the observed obstacles"
            f" (within {GOAL_MARGIN_M * 1000:g} mm) or with the robot itself"
        )
    clear = clear[np.argsort(np.linalg.norm(clear - start, axis=1), kind="stable")]  # nearest first
    if rule == "nearest":
        return clear[0]
    blocked = []
    # A few candidates at a time, nearest first: the first with a clear path is the rule's, and the rest need no
    # checking (a cloud's checker takes its states one by one).
    for first in range(0, len(clear), _PATHS_PER_CHECK):
        share = blocked_share(checker, start, clear[first : first + _PATHS_PER_CHECK])
        if (share == 0.0).any():
            return clear[first + int(np.argmax(share == 0.0))]
        blocked.append(share)
    return clear[int(np.argmin(np.concatenate(blocked)))]


def blocked_share(checker, start: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """For each goal `(G, 7)`, the share of the states of its straight joint-space path from `start` (every
    `GOAL_PATH_STEP_RAD`, the start excluded, the goal included) that `checker` rejects: `(G,)`."""
    steps = np.maximum(1, np.ceil(np.abs(goals - start).max(axis=1) / GOAL_PATH_STEP_RAD).astype(int))
    states = np.concatenate(
        [start + (g - start) * (np.arange(1, n + 1) / n)[:, None] for g, n in zip(goals, steps, strict=True)]
    )
    valid = np.asarray(checker.valid_batch(states), dtype=np.float64)
    return 1.0 - np.add.reduceat(valid, np.concatenate([[0], np.cumsum(steps)[:-1]])) / steps


def observed_checker(cuboids=None, cylinders=None, cloud=None):
    """The checker `choose_goal` uses for what a caller observes: the scene's primitives (fully observed) or an
    obstacle cloud `(N, 3)` (a depth camera; never the true scene behind it), at `GOAL_MARGIN_M`."""
    if cloud is not None:
        from lerobot_avoid_everything.collision.occupancy import OccupancyChecker

        return OccupancyChecker(np.asarray(cloud, dtype=np.float64).reshape(-1, 3), 0.0, margin=GOAL_MARGIN_M)
    if cuboids is None or cylinders is None:
        raise ValueError("observed_checker needs the scene's `cuboids` and `cylinders`, or a `cloud`")
    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker

    return PlannerCollisionChecker(np.asarray(cuboids), np.asarray(cylinders), margin=GOAL_MARGIN_M)
