"""The CPU preset learns the expert's step (not only memorises it): after a short run on a small tabletop set,
the teacher-forced step on held-out episodes points the expert's way."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.data.frames import read_frames
from lerobot_avoid_everything.data.generation import GenerationConfig, build

ROOT = Path(__file__).resolve().parents[2]
STEPS = 700  # AdamW steps of batch 32 (about 3 minutes on 2 cores)
KEYS = (
    "observation.state",
    "observation.target",
    "observation.goal",
    "observation.scene.cuboids",
    "observation.scene.cylinders",
    "action",
)


@pytest.fixture(scope="module")
def tabletop_frames(tmp_path_factory):
    root = tmp_path_factory.mktemp("learning") / "tabletop"
    # The shipped recipe's timing (README): near-constant speed, every step well above the input noise.
    build(
        GenerationConfig(family="tabletop", num_scenes=150, problems_per_scene=4, seed=3, expert={"timing": "cruise"}),
        root,
        "local/learning_tabletop",
        workers=2,
        progress=False,
    )
    frames = read_frames(root)
    return {k: torch.from_numpy(frames[k].astype(np.float32)) for k in KEYS}, torch.from_numpy(frames["episode_index"])


def test_cpu_preset_step_generalises_to_held_out_episodes(tabletop_frames, scene_policy):
    frames, episodes = tabletop_frames
    held_out = episodes % 5 == 0  # a fifth of the episodes, never trained on
    train = {k: v[~held_out] for k, v in frames.items()}
    test = {k: v[held_out] for k, v in frames.items()}

    preset = json.loads((ROOT / "configs" / "train_cpu.json").read_text())["policy"]
    for key in ("type", "device", "push_to_hub"):
        preset.pop(key)
    policy = scene_policy(**preset).train()
    cfg = policy.config
    optimizer = cfg.get_optimizer_preset().build(policy.parameters())
    scheduler = cfg.get_scheduler_preset().build(optimizer, STEPS)
    gen = torch.Generator().manual_seed(0)
    for _ in range(STEPS):
        idx = torch.randint(0, len(train["action"]), (32,), generator=gen)
        loss, _ = policy({k: v[idx] for k, v in train.items()})
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer_grad_clip_norm)
        optimizer.step()
        scheduler.step()

    moving = (test["action"] - test["observation.state"]).norm(dim=-1) > 1e-4
    batch = {k: v[moving][:400] for k, v in test.items()}
    policy.config.deterministic = True
    predicted = policy.select_action(batch) - batch["observation.state"]
    expert = batch["action"] - batch["observation.state"]
    cosine = torch.nn.functional.cosine_similarity(predicted, expert, dim=-1).mean().item()
    ratio = (predicted.norm(dim=-1) / expert.norm(dim=-1)).mean().item()
    # The baseline beside it: the training set's mean step, the best answer that ignores the input.
    mean_step = (train["action"] - train["observation.state"]).mean(0, keepdim=True)
    baseline = torch.nn.functional.cosine_similarity(mean_step.expand_as(expert), expert, dim=-1).mean().item()
    # 0.82-0.83 here across initial seeds, 0.75 on CI's machine: the planner's wall-clock budget makes a slightly
    # different dataset there (564 episodes, 573 here). The mean step scores about 0, and the network before the
    # fixes of benchmarks/RESULTS.md ("Learning") scored 0.31 after 5,000 steps.
    assert cosine >= 0.65 and cosine >= baseline + 0.5, (
        f"held-out teacher-forced cosine {cosine:.2f} (step ratio {ratio:.2f}) after {STEPS} steps;"
        f" the mean-step baseline {baseline:.2f}"
    )
