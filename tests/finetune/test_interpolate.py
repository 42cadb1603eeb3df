"""WiSE-FT interpolation (`finetune.interpolate`): the endpoints are the two checkpoints, the point between them is
their weights' mix, it loads and acts, and checkpoints that cannot be mixed are refused by name."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from safetensors.torch import load_file, save_file

from lerobot_avoid_everything.finetune.interpolate import interpolate_checkpoint, interpolate_state


def _moved_copy(base, out):
    """`base` with every floating weight moved by a fixed, seeded amount: what a fine-tuning leaves."""
    shutil.copytree(base, out)
    g = torch.Generator().manual_seed(0)
    state = load_file(base / "model.safetensors")
    moved = {
        k: v + 0.1 * torch.randn(v.shape, generator=g) if v.is_floating_point() else v + 5 for k, v in state.items()
    }
    save_file(moved, out / "model.safetensors")
    return out


def _act(path, frame_batch):
    from lerobot_avoid_everything.policy.loading import load_policy

    policy, pre, post = load_policy(str(path))
    return post(policy.select_action(pre(dict(frame_batch))))


@pytest.fixture(scope="module")
def frame_batch(cubby_dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, repo_id = cubby_dataset
    ds = LeRobotDataset(repo_id, root=root)
    keys = ("observation.state", "observation.target", "observation.goal")
    keys += ("observation.scene.cuboids", "observation.scene.cylinders")
    frames = [ds[i] for i in (0, 7, 13)]
    return {k: torch.stack([f[k] for f in frames]) for k in keys}


def test_the_endpoints_are_the_two_checkpoints_and_the_middle_their_mix(tiny_checkpoint, frame_batch, tmp_path):
    tuned = _moved_copy(tiny_checkpoint, tmp_path / "tuned")
    base_w, tuned_w = load_file(tiny_checkpoint / "model.safetensors"), load_file(tuned / "model.safetensors")
    acts = {}
    for alpha in (0.0, 0.5, 1.0):
        out = interpolate_checkpoint(tiny_checkpoint, tuned, alpha, tmp_path / f"a{alpha}")
        mixed = load_file(out / "model.safetensors")
        for k, v in mixed.items():
            expected = (1 - alpha) * base_w[k] + alpha * tuned_w[k] if v.is_floating_point() else tuned_w[k]
            torch.testing.assert_close(v, expected, rtol=0, atol=1e-6)
        assert json.loads((out / "interpolation.json").read_text())["alpha"] == alpha
        acts[alpha] = _act(out, frame_batch)
    torch.testing.assert_close(acts[0.0], _act(tiny_checkpoint, frame_batch), rtol=0, atol=0)
    torch.testing.assert_close(acts[1.0], _act(tuned, frame_batch), rtol=0, atol=0)
    assert not torch.equal(acts[0.5], acts[0.0]) and not torch.equal(acts[0.5], acts[1.0])


def test_checkpoints_that_cannot_be_mixed_are_refused_by_name(tiny_checkpoint, tmp_path):
    state = load_file(tiny_checkpoint / "model.safetensors")
    with pytest.raises(ValueError, match=r"alpha must lie in \[0, 1\]"):
        interpolate_state(state, state, 1.5)
    name = next(iter(state))
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        interpolate_state(state, {k: v for k, v in state.items() if k != name}, 0.5)
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        interpolate_state(state, {**state, name: state[name].double()}, 0.5)

    other = _moved_copy(tiny_checkpoint, tmp_path / "renormalised")
    stats = next(other.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))
    save_file({k: v + 1 for k, v in load_file(stats).items()}, stats)
    with pytest.raises(ValueError, match=stats.name):
        interpolate_checkpoint(tiny_checkpoint, other, 0.5, tmp_path / "out")
    with pytest.raises(ValueError, match="finetuned"):
        interpolate_checkpoint(tiny_checkpoint, tmp_path / "missing", 0.5, tmp_path / "out")
