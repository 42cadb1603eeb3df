"""ROPE, Refining on Optimized Policy Experts (appendix D, Algorithm 1; shared/reference/FACTS.md §6).

From dataset states, the latest policy is rolled out for up to `horizon` steps. A rollout stops when its next
configuration would collide (sphere model): that configuration is corrected by Adam on the collision hinge
over the spheres (`correct_configurations`, optionally no farther from the target) and `(state, corrected next,
target, goal, scene)` goes to the correction buffer; or when it reaches the target or the horizon: the original
expert sample goes to the collision-free buffer (every sample with `keep_collided_samples`). Training batches
hold a fraction `ratio` of corrections (`RopeBuffers.pop_batch`). With `rollout_families`, only those families'
samples are rolled out; the others are imitated as they are.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor

from lerobot_avoid_everything.collision.batched import sphere_clearances
from lerobot_avoid_everything.contract import OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
from lerobot_avoid_everything.geometry.camera import DEPTH_CLOUD_POINTS, random_camera_views
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.task import GOAL_RULES, is_reached, pose_errors_batched

# What a sample's problem carries, copied with each of its states. The goal configuration stays the problem's
# (chosen once per target, `task.choose_goal`): a rollout from a dataset state is handed its episode's goal, or
# with `rollout_goal_rule` the goal that rule gives its episode's problem.
PROBLEM_KEYS = (OBS_TARGET, OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS)
SAMPLE_KEYS = (OBS_STATE, ACTION, *PROBLEM_KEYS)


def sample_keys(features) -> tuple[str, ...]:
    """The `SAMPLE_KEYS` among a dataset's features or a batch's keys (a dataset built before goals were
    recorded has no `observation.goal`)."""
    return tuple(k for k in SAMPLE_KEYS if k in features)


@dataclass
class RopeConfig:
    ratio: float = 0.2  # r: fraction of corrected states per gradient batch
    horizon: int = 50  # N: rollout steps from each dataset state
    rollout_batch_size: int = 32  # dataset states rolled out together
    correction_lr: float = 1e-3  # Adam on the joint configuration
    correction_iterations: int = 200
    clearance: float = 0.001  # m every sphere must clear for a correction to count
    max_penetration: float = 0.03  # m: deeper collisions are not corrected (give up)
    max_idle_rounds: int = 200  # stop when this many rollout rounds in a row leave the buffers short of a batch
    # Algorithm 1 keeps a dataset sample for imitation only where its rollout did not collide, so the states the
    # network fails from are taught only by corrections that push it back. True keeps every rolled-out sample for
    # imitation, the corrections still added. Measured on the shipped checkpoint at r = 0.5, it does not undo
    # ROPE's stop-short trade (benchmarks/RESULTS.md "finetune_nearest"), so the paper's rule stays the default.
    keep_collided_samples: bool = False
    # The hinge alone pushes the hand off what it hits, which at an opening's edge is partly back the way it came.
    # In the shipped checkpoint's rollouts, more than four corrections in five leave the hand farther from the target
    # than the colliding step (median 1.1 cm, against the step's own 2.5 cm of progress), and fine-tuned on them
    # the network steps shorter where it collides: the arm stops short (benchmarks/RESULTS.md
    # "correction_progress").
    # True also keeps the hand no farther from the target than the colliding step (`PROGRESS_TOLERANCE`);
    # measured at r = 0.5, it keeps the reach and success the hinge alone trades away ("finetune_progress").
    correction_keeps_progress: bool = False
    # Rollouts are handed their episode's recorded goal. Data planned to another rule than the one every test
    # hands the policy (`--goal-rule nearest` data, tested with `task.choose_goal`'s default) then corrects the
    # network's collisions on its way to goals it is never handed. A rule name hands each rollout that rule's goal
    # for its episode's start (`episode_goals`); the corrections carry it, the imitation part keeps the data's.
    rollout_goal_rule: str | None = None
    # The families whose samples are rolled out and corrected, joined by "," as the builder's `family`
    # ("tabletop,cubby"); the other families' samples go to the imitation part as they are, unrolled. Fine-tuned on
    # tabletop and cubby alone, the network loses dresser success, and rolled out on all four families the
    # corrections spread over them and cubby's gain goes (benchmarks/RESULTS.md "ship_check",
    # "finetune_four_nearest_progress"): this keeps the corrections of the two and imitates the four. None: all.
    rollout_families: str | None = None

    def __post_init__(self):
        if not 0.0 <= self.ratio <= 1.0:
            raise ValueError(f"`rope.ratio` must be in [0, 1], got {self.ratio}")
        for name in ("horizon", "rollout_batch_size", "correction_iterations", "max_idle_rounds"):
            if getattr(self, name) < 1:
                raise ValueError(f"`rope.{name}` must be >= 1, got {getattr(self, name)}")
        if not (self.correction_lr > 0 and self.clearance >= 0 and self.max_penetration > 0):
            raise ValueError("`rope.correction_lr` and `rope.max_penetration` must be > 0, `rope.clearance` >= 0")
        if self.rollout_goal_rule is not None and self.rollout_goal_rule not in GOAL_RULES:
            raise ValueError(
                f"`rope.rollout_goal_rule` must be one of {tuple(GOAL_RULES)}, got {self.rollout_goal_rule!r}"
            )
        if self.rollout_families is not None:
            from lerobot_avoid_everything.scenes.families import FAMILIES

            names = self.rollout_families.split(",")
            if not all(n in FAMILIES for n in names) or len(set(names)) != len(names):
                raise ValueError(
                    f"`rope.rollout_families` must be distinct families of {tuple(FAMILIES)} joined by ',', got"
                    f" {self.rollout_families!r}"
                )

    def rolled_out(self, tasks: list[str]) -> Tensor | None:
        """`(B,)` bool: which samples of a batch (their `task`, "family/type") are rolled out; None: all."""
        if self.rollout_families is None:
            return None
        families = self.rollout_families.split(",")
        return torch.tensor([t.split("/")[0] in families for t in tasks], dtype=torch.bool)


PROGRESS_TOLERANCE = 0.001  # m a correction that keeps progress may leave the hand farther from the target
# Against the hinge, per metre the hand ends farther than the colliding step. 1, 3 and 10 corrected the same share
# of the shipped checkpoint's colliding rollouts (92–94 %, the hinge alone 99 %).
PROGRESS_WEIGHT = 3.0


def correct_configurations(
    q: Tensor, cuboids: Tensor, cylinders: Tensor, cfg: RopeConfig, target: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Push colliding configurations `(B, 7)` out of collision: `(corrected, ok)`.

    Adam (lr `correction_lr`) on `sum relu(clearance − sphere clearance)` for up to `correction_iterations`
    steps, inside the joint limits; a configuration stops moving once every sphere clears by `clearance`.
    With `cfg.correction_keeps_progress`, the objective adds `PROGRESS_WEIGHT` times how much farther the hand
    is from `target` (`(B, 7)`) than at `q`, and a configuration stops only once it also lies within
    `PROGRESS_TOLERANCE` of `q`'s distance.
    `ok` is False where the start was deeper than `max_penetration` or the budget ran out (keeping progress: also
    where only a retreat clears, which then teaches nothing).
    """
    keep = cfg.correction_keeps_progress
    if keep and target is None:
        raise ValueError("`rope.correction_keeps_progress` needs each correction's `target`")
    # Exact only where the hinge is non-zero: the clustered clearances are lower bounds beyond it.
    exact = cfg.clearance + 1e-9
    with torch.no_grad():
        depth = -sphere_clearances(q, cuboids, cylinders, exact).amin(dim=-1)
        reach = pose_errors_batched(q, target)[0] if keep else None

    def check(x: Tensor) -> tuple[Tensor, Tensor]:
        clear = sphere_clearances(x, cuboids, cylinders, exact)
        farther = pose_errors_batched(x, target)[0] - reach if keep else torch.zeros_like(depth)
        done = (clear.amin(dim=-1) >= cfg.clearance) & (farther <= PROGRESS_TOLERANCE)
        return done, torch.relu(cfg.clearance - clear).sum(dim=-1) + PROGRESS_WEIGHT * torch.relu(farther)

    x = q.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=cfg.correction_lr)
    for _ in range(cfg.correction_iterations):
        done, loss = check(x)
        if bool(done.all()):
            break
        opt.zero_grad()
        (loss * (~done)).sum().backward()
        opt.step()
        with torch.no_grad():
            x.copy_(C.clamp_to_limits(x))
    with torch.no_grad():
        done, _ = check(x)
    return x.detach(), done & (depth <= cfg.max_penetration)


def episode_goals(root, rule: str) -> Tensor:
    """`(num_episodes, 7)`, row `e` the goal `task.choose_goal(rule)` gives episode `e`'s problem (its first
    frame's start, target and scene primitives, fully observed), as a test would hand it; an episode whose
    target has no admissible goal by the rule keeps its recorded one."""
    import json
    from pathlib import Path

    import numpy as np

    from lerobot_avoid_everything.data.frames import read_frames
    from lerobot_avoid_everything.task import NoAdmissibleGoalError, choose_goal, observed_checker

    if OBS_GOAL not in json.loads((Path(root) / "meta" / "info.json").read_text())["features"]:
        raise ValueError(f"{root} records no `{OBS_GOAL}` (built before goals were): no goal to hand rollouts instead")
    f = read_frames(
        root, ["episode_index", "frame_index", OBS_STATE, OBS_TARGET, OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS]
    )
    first = np.flatnonzero(f["frame_index"] == 0)
    first = first[np.argsort(f["episode_index"][first], kind="stable")]
    if not np.array_equal(f["episode_index"][first], np.arange(len(first))):
        raise ValueError(f"{root}: episodes are not numbered 0..{len(first) - 1}, each with a frame 0")
    goals = f[OBS_GOAL][first].astype(np.float64)
    for e, i in enumerate(first):
        checker = observed_checker(f[OBS_SCENE_CUBOIDS][i], f[OBS_SCENE_CYLINDERS][i].reshape(-1, 9))
        with contextlib.suppress(NoAdmissibleGoalError):  # the recorded goal stays
            goals[e] = choose_goal(
                f[OBS_TARGET][i].astype(np.float64), f[OBS_STATE][i].astype(np.float64), checker, rule
            )
    return torch.as_tensor(goals, dtype=torch.float32)


def reached(q: Tensor, target: Tensor) -> Tensor:
    """`(B,)` bool: the gripper at `q` reaches `target` (xyz + wxyz; `task.is_reached`)."""
    return is_reached(*pose_errors_batched(q, target))


@torch.no_grad()
def rollout(policy, batch: dict[str, Tensor], horizon: int) -> dict[str, Tensor]:
    """Roll the policy out from the batch's states: per rollout the states visited `(B, horizon + 1, 7)`,
    `steps (B,)` taken, and how it ended: `collided (B,)` (the last step's configuration collides, sphere
    model), `reached (B,)`. A rollout stops at its first collision or on reaching. The network alone
    (`predict_action_chunk`), whatever `policy.config.guard` says: ROPE and DAgger learn from its collisions,
    which the run-time guard would hide.

    A `camera_cloud_share` of the rollouts (the policy's config, 0 by default) observe what the env's randomised
    depth camera would see of their scene (`geometry.camera`, one view per rollout, as the env's camera is fixed
    per episode) instead of its primitives: their collisions are those the network makes from depth, mostly with
    geometry the view hides, and they are judged and corrected against the whole scene."""
    from lerobot_avoid_everything.collision.batched import scene_collision

    q = batch[OBS_STATE].float()
    B = q.shape[0]
    states = q.new_zeros(B, horizon + 1, 7)
    states[:, 0] = q
    active = torch.ones(B, dtype=torch.bool, device=q.device)
    steps = torch.zeros(B, dtype=torch.long, device=q.device)
    collided = torch.zeros_like(active)
    done_reached = torch.zeros_like(active)
    was_training = policy.training
    policy.eval()
    problem = {k: batch[k].float() for k in PROBLEM_KEYS if k in batch}
    cub, cyl, tgt = problem[OBS_SCENE_CUBOIDS], problem[OBS_SCENE_CYLINDERS], problem[OBS_TARGET]
    share = getattr(policy.config, "camera_cloud_share", 0.0)
    from_camera = torch.zeros_like(active)
    if share > 0:  # no draw otherwise: a run without the share keeps the random stream it had before
        from_camera = torch.rand(B, device=q.device) < share
    clouds = {}
    if bool(from_camera.any()):
        clouds[OBS_ENV_STATE] = q.new_zeros(B, DEPTH_CLOUD_POINTS, 3)
        clouds[OBS_ENV_STATE][from_camera] = random_camera_views(cub[from_camera], cyl[from_camera], DEPTH_CLOUD_POINTS)
    for j in range(1, horizon + 1):
        idx = active.nonzero()[:, 0]
        if len(idx) == 0:
            break
        nxt_all = q.clone()
        for rows, seen in ((idx[from_camera[idx]], clouds), (idx[~from_camera[idx]], {})):
            if len(rows):
                sub = {OBS_STATE: q[rows], **{k: v[rows] for k, v in (problem | seen).items()}}
                nxt_all[rows] = policy.predict_action_chunk(sub)[:, 0].float()  # a cloud is read before primitives
        nxt = nxt_all[idx]
        states[idx, j] = nxt
        steps[idx] = j
        hit = scene_collision(nxt, cub[idx], cyl[idx])
        got = reached(nxt, tgt[idx]) & ~hit
        collided[idx[hit]] = True
        done_reached[idx[got]] = True
        q = q.clone()
        q[idx] = nxt
        active[idx[hit | got]] = False
    policy.train(was_training)
    return {"states": states, "steps": steps, "collided": collided, "reached": done_reached}


class RopeBuffers:
    """The two buffers of Algorithm 1: corrected samples and collision-free expert samples (CPU tensors)."""

    def __init__(self, cfg: RopeConfig, keys: tuple[str, ...] = SAMPLE_KEYS):
        self.cfg, self.keys = cfg, keys  # what each sample carries (`sample_keys` of the dataset)
        self.corrected: dict[str, list[Tensor]] = {k: [] for k in keys}
        self.free: dict[str, list[Tensor]] = {k: [] for k in keys}
        self.stats = {"rollouts": 0, "collided": 0, "corrected": 0, "gave_up": 0, "reached": 0, "imitated_unrolled": 0}

    @staticmethod
    def _size(buf) -> int:
        return sum(len(t) for t in buf[OBS_STATE])

    def __len__(self) -> int:
        return self._size(self.corrected) + self._size(self.free)

    def collect(
        self, policy, batch: dict[str, Tensor], goal: Tensor | None = None, rolled: Tensor | None = None
    ) -> None:
        """One round of lines 7–23 of Algorithm 1 for a batch of dataset samples; `goal (B, 7)`, when given, is
        what the rollouts and their corrections are handed instead of the samples' own (`rollout_goal_rule`).
        `rolled (B,)` bool, when given, names the samples rolled out; the others go to the collision-free buffer
        as they are (`rollout_families`)."""
        if rolled is not None:
            rolled = rolled.to(batch[OBS_STATE].device)
            unrolled = (~rolled).nonzero()[:, 0]
            for k in self.keys:
                self.free[k].append(batch[k][unrolled].detach().float().cpu())
            self.stats["imitated_unrolled"] += len(unrolled)
            if not bool(rolled.any()):
                return
            batch = {k: batch[k][rolled] for k in self.keys}
            goal = None if goal is None else goal[rolled]
        handed = batch if goal is None else {**batch, OBS_GOAL: goal}
        out = rollout(policy, handed, self.cfg.horizon)
        B = len(out["steps"])
        self.stats["rollouts"] += B
        self.stats["collided"] += int(out["collided"].sum())
        self.stats["reached"] += int(out["reached"].sum())
        cpu = {k: batch[k].detach().float().cpu() for k in self.keys}
        hit = out["collided"].nonzero()[:, 0].cpu()
        if len(hit):
            steps = out["steps"][hit.to(out["steps"].device)]
            rows = hit.to(out["states"].device)
            prev = out["states"][rows, steps - 1].cpu()
            bad = out["states"][rows, steps].cpu()
            fixed, ok = correct_configurations(
                bad.double(),
                cpu[OBS_SCENE_CUBOIDS][hit].double(),
                cpu[OBS_SCENE_CYLINDERS][hit].double(),
                self.cfg,
                target=cpu[OBS_TARGET][hit].double(),
            )
            self.stats["corrected"] += int(ok.sum())
            self.stats["gave_up"] += int((~ok).sum())
            keep = hit[ok]
            if len(keep):
                self.corrected[OBS_STATE].append(prev[ok])
                self.corrected[ACTION].append(fixed[ok].float())
                for k in (k for k in self.keys if k in PROBLEM_KEYS):
                    self.corrected[k].append(handed[k].detach().float().cpu()[keep])
        free = torch.arange(B) if self.cfg.keep_collided_samples else (~out["collided"]).nonzero()[:, 0].cpu()
        if len(free):
            for k in self.keys:
                self.free[k].append(cpu[k][free])

    def ready(self, batch_size: int) -> bool:
        n_corr = round(self.cfg.ratio * batch_size)
        return self._size(self.corrected) >= n_corr and self._size(self.free) >= batch_size - n_corr

    def pop_batch(self, batch_size: int) -> dict[str, Tensor]:
        """`round(ratio · b)` corrections and the rest collision-free samples (first in, first out)."""
        n_corr = round(self.cfg.ratio * batch_size)
        parts = []
        for buf, n in ((self.corrected, n_corr), (self.free, batch_size - n_corr)):
            if n == 0:
                continue
            cat = {k: torch.cat(v) for k, v in buf.items()}
            parts.append({k: t[:n] for k, t in cat.items()})
            for k in buf:
                buf[k] = [cat[k][n:]] if len(cat[k]) > n else []
        batch = {k: torch.cat([p[k] for p in parts]) for k in self.keys}
        batch["is_correction"] = torch.arange(batch_size) < n_corr
        return batch
