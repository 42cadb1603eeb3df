"""The CPU preset memorises a small fixed dataset: the BC loss falls at least tenfold in a stated budget."""

import json
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.feature_utils import dataset_to_policy_features

from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

ROOT = Path(__file__).resolve().parents[2]
STEPS = 400  # the budget: 400 AdamW steps on one batch of 8 frames (about 45 s on 2 cores)


def test_cpu_preset_overfits_a_small_fixed_dataset(cubby_dataset):
    root, repo_id = cubby_dataset
    ds = LeRobotDataset(repo_id, root=root)
    # Two frames of each episode, a quarter and 60 % of the way along: distinct states, one batch.
    episodes = np.asarray(ds.hf_dataset["episode_index"])
    idx = [
        int(f[int(len(f) * r)])
        for e in np.unique(episodes)
        for f in [np.nonzero(episodes == e)[0]]
        for r in (0.25, 0.6)
    ]
    batch = next(iter(torch.utils.data.DataLoader(torch.utils.data.Subset(ds, idx[:8]), batch_size=8)))

    preset = json.loads((ROOT / "configs" / "train_cpu.json").read_text())["policy"]
    for key in ("type", "device", "push_to_hub"):
        preset.pop(key)
    features = dataset_to_policy_features(ds.meta.features)
    cfg = AvoidEverythingConfig(
        input_features={k: f for k, f in features.items() if k != "action"},
        output_features={"action": features["action"]},
        device="cpu",
        # A fixed dataset: no input noise, fixed obstacle samples and FPS starts (the augmentations are what a
        # real run generalises with; here they would only measure how fast they are memorised).
        **{**preset, "input_noise_std": 0.0, "deterministic": True},
    )
    policy = AvoidEverythingPolicy(cfg).train()
    optimizer = cfg.get_optimizer_preset().build(policy.parameters())
    scheduler = cfg.get_scheduler_preset().build(optimizer, STEPS)
    bc = []
    for _ in range(STEPS):
        loss, info = policy(batch)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer_grad_clip_norm)
        optimizer.step()
        scheduler.step()
        bc.append(info["bc"])
    first, last = np.mean(bc[:10]), np.mean(bc[-10:])
    assert first / last >= 10.0, f"BC loss fell only {first / last:.1f}x ({first:.4f} -> {last:.4f}) in {STEPS} steps"
