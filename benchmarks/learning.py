"""In-process learning runs on a LeRobotDataset's frames: the Mπformer against a plain MLP control.

Both train with the policy's own loss (`AvoidEverythingPolicy.forward`: task-space BC + collision hinge, the
same input noise), the same batches, optimiser and schedule; only the network that maps the inputs to Δq
differs. The control is a 3-layer MLP on (normalised joints, target pose), and with `goal=True` also the
normalised goal configuration and its difference from the joints: it sees the target exactly and no obstacles,
so it bounds how fast the target-reaching part of the task can be learnt from these frames.

Teacher-forced figures on held-out episodes: the cosine between the predicted and the expert joint step, and
the ratio of their lengths (1 = the expert's speed), for frames where the expert moves.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import nn

from lerobot_avoid_everything.contract import OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy
from lerobot_avoid_everything.robot.constants import normalize_joints, unnormalize_joints

KEYS = (OBS_STATE, OBS_TARGET, OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, ACTION)


def load_frames(root: str | Path) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Every frame of a dataset as float32 tensors keyed by the contract, and the episode index per frame."""
    from lerobot_avoid_everything.data.frames import read_frames

    frames = read_frames(root)
    return {k: torch.from_numpy(frames[k].astype(np.float32)) for k in KEYS}, torch.from_numpy(frames["episode_index"])


def split_by_episode(frames: dict, episodes: torch.Tensor, held_out: float = 0.1, seed: int = 0):
    eps = episodes.unique()
    perm = eps[torch.randperm(len(eps), generator=torch.Generator().manual_seed(seed))]
    test = set(perm[: max(1, int(len(eps) * held_out))].tolist())
    mask = torch.tensor([int(e) in test for e in episodes])
    return {k: v[~mask] for k, v in frames.items()}, {k: v[mask] for k, v in frames.items()}


class MLPControl(AvoidEverythingPolicy):
    """The control network: Δq = MLP(q_n, target pose); the rest (loss, noise, clamp) is the policy's."""

    def __init__(self, config: AvoidEverythingConfig, width: int = 256, goal: bool = False):
        super().__init__(config)
        self.goal = goal
        self.model = nn.Sequential(
            nn.Linear(28 if goal else 14, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, 7)
        )

    def _next_configuration(self, q, batch):
        q_n = normalize_joints(q)
        inputs = [q_n, batch[OBS_TARGET].to(q.dtype)]
        if self.goal:
            g_n = normalize_joints(batch[OBS_GOAL].to(q.dtype))
            inputs += [g_n, g_n - q_n]
        delta = self.model(torch.cat(inputs, dim=-1))
        return unnormalize_joints((q_n + delta).clamp(-1.0, 1.0))


def features() -> tuple[dict, dict]:
    from lerobot.configs.types import FeatureType, PolicyFeature

    inputs = {
        "observation.state": PolicyFeature(FeatureType.STATE, (7,)),
        OBS_TARGET: PolicyFeature(FeatureType.STATE, (7,)),
        OBS_GOAL: PolicyFeature(FeatureType.STATE, (7,)),
        OBS_SCENE_CUBOIDS: PolicyFeature(FeatureType.ENV, (40, 10)),
        OBS_SCENE_CYLINDERS: PolicyFeature(FeatureType.ENV, (16, 9)),
    }
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (7,))}


def make_policy(kind: str, overrides: dict, seed: int = 0) -> AvoidEverythingPolicy:
    """`kind`: "mpiformer", "mlp" (joints + target pose) or "mlp_goal" (+ the goal configuration)."""
    torch.manual_seed(seed)
    inputs, outputs = features()
    cfg = AvoidEverythingConfig(input_features=inputs, output_features=outputs, device="cpu", **overrides)
    return MLPControl(cfg, goal=kind == "mlp_goal") if kind.startswith("mlp") else AvoidEverythingPolicy(cfg)


@torch.no_grad()
def teacher_forced(policy: AvoidEverythingPolicy, held: dict, max_frames: int = 512) -> dict:
    """Cosine and length ratio of the predicted to the expert step on held-out frames where the expert moves."""
    policy.eval()
    was = policy.config.deterministic
    policy.config.deterministic = True
    q, a = held["observation.state"], held["action"]
    moving = (a - q).norm(dim=-1) > 1e-4
    idx = moving.nonzero()[:, 0][:max_frames]
    batch = {k: v[idx] for k, v in held.items()}
    preds = [
        policy._next_configuration(batch["observation.state"][i : i + 64], {k: v[i : i + 64] for k, v in batch.items()})
        for i in range(0, len(idx), 64)
    ]
    step_pred = torch.cat(preds) - batch["observation.state"]
    step_exp = batch["action"] - batch["observation.state"]
    cos = nn.functional.cosine_similarity(step_pred, step_exp, dim=-1)
    ratio = step_pred.norm(dim=-1) / step_exp.norm(dim=-1)
    policy.config.deterministic = was
    policy.train()
    return {"cosine": float(cos.mean()), "step_ratio": float(ratio.mean())}


def train(
    policy: AvoidEverythingPolicy,
    train_frames: dict,
    held: dict,
    steps: int,
    batch_size: int,
    eval_every: int,
    seed: int = 0,
    log=print,
    on_eval=None,
) -> list[dict]:
    """AdamW with the config's preset and schedule; a curve of teacher-forced figures against samples."""
    cfg = policy.config
    opt = cfg.get_optimizer_preset().build(policy.get_optim_params())
    sched = cfg.get_scheduler_preset().build(opt, steps)
    gen = torch.Generator().manual_seed(seed)
    n = len(train_frames["action"])
    curve, t0 = [], time.perf_counter()
    policy.train()
    for step in range(1, steps + 1):
        idx = torch.randint(0, n, (batch_size,), generator=gen)
        loss, info = policy.forward({k: v[idx] for k, v in train_frames.items()})
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer_grad_clip_norm)
        opt.step()
        sched.step()
        if step % eval_every == 0 or step == steps:
            row = {
                "step": step,
                "samples": step * batch_size,
                "loss": float(loss),
                **teacher_forced(policy, held),
                "seconds": time.perf_counter() - t0,
            }
            if on_eval is not None:
                row.update(on_eval(policy))
            curve.append(row)
            log(json.dumps(row))
    return curve


@torch.no_grad()
def closed_loop(policy: AvoidEverythingPolicy, problems: list, horizon: int = 70) -> dict:
    """Batched closed-loop rollouts through the env's step (the evaluation protocol): shares of problems
    reached (1 cm, 15°), collided (sphere model) and solved (reached with no collision so far), and the share
    solved per problem type (`success_by_type`)."""
    from lerobot_avoid_everything.sim.env import AvoidEverythingEnv

    was = policy.config.deterministic
    policy.config.deterministic = True
    policy.eval()
    envs, obs = [], []
    for p in problems:
        env = AvoidEverythingEnv(task=p.family, obs_type="scene", episode_length=horizon, render_mode=None)
        o, _ = env.reset(seed=0, options={"problem": p})
        envs.append(env)
        obs.append(o)
    keys = {
        "agent_pos": "observation.state",
        "target": OBS_TARGET,
        "goal": OBS_GOAL,
        "scene.cuboids": OBS_SCENE_CUBOIDS,
        "scene.cylinders": OBS_SCENE_CYLINDERS,
    }
    active = list(range(len(envs)))
    reached, collided, solved = np.zeros(len(envs), bool), np.zeros(len(envs), bool), np.zeros(len(envs), bool)
    for _ in range(horizon):
        if not active:
            break
        batch = {k: torch.from_numpy(np.stack([obs[j][o] for j in active])) for o, k in keys.items()}
        actions = policy.select_action(batch).numpy()
        still = []
        for a, j in zip(actions, active, strict=True):
            obs[j], _, terminated, truncated, info = envs[j].step(a)
            collided[j] |= info["sphere_collision"]
            if terminated:
                reached[j], solved[j] = True, info["is_success"]
            elif not truncated:
                still.append(j)
        active = still
    for env in envs:
        env.close()
    policy.config.deterministic = was
    policy.train()
    types = sorted({p.problem_type for p in problems})
    by_type = {t: float(np.mean([solved[i] for i, p in enumerate(problems) if p.problem_type == t])) for t in types}
    return {
        "success": float(solved.mean()),
        "reached": float(reached.mean()),
        "collided": float(collided.mean()),
        "success_by_type": by_type,
    }


def cpu_preset(**extra) -> dict:
    """The CPU preset's policy fields (`configs/train_cpu.json`) with `extra` on top."""
    from benchmarks._results import cpu_preset_overrides

    return {**cpu_preset_overrides(), **extra}


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("root")
    ap.add_argument("--kind", default="mpiformer")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--eval-every", type=int, default=200)
    ap.add_argument("--set", nargs="*", default=[], help="config overrides key=json")
    args = ap.parse_args()
    frames, eps = load_frames(args.root)
    tr, held = split_by_episode(frames, eps)
    over = cpu_preset(**{k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)})
    over.setdefault("optimizer_warmup_steps", 100)
    print(f"{len(tr['action'])} train frames, {len(held['action'])} held out; {args.kind} {args.set}")
    p = make_policy(args.kind, over)
    print("params", sum(x.numel() for x in p.parameters()))
    train(p, tr, held, args.steps, args.batch, args.eval_every)
