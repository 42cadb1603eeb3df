"""Training on several processes through LeRobot's own launch path (torchrun; gloo on this CPU): two processes
of batch B/2 make the first update one process of batch B makes, and their checkpoint reloads (issue 29)."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file


def _torchrun(killable, nproc: int, args: list[str], cwd: Path):
    import os

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}"]
    return killable([*cmd, "-m", "lerobot.scripts.lerobot_train", *args], env=env, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def first_updates(tiny_train_args, tmp_path_factory, killable):
    """The weights after one update: one process of batch 8, and two of batch 4 (same seed, same data order)."""
    # Deterministic forward (fixed FPS start, batch-invariant obstacle samples), no input noise, no dropout: what
    # is left to differ between the runs is how the batch is split.
    exact = ["--policy.deterministic=true", "--policy.input_noise_std=0", "--policy.dropout=0", "--seed=3"]
    base = [a for a in tiny_train_args if not a.startswith(("--batch_size", "--save_freq"))]
    runs = {}
    for nproc, batch in ((1, 8), (2, 4)):
        out = tmp_path_factory.mktemp(f"ddp{nproc}") / "run"
        args = [*base, *exact, f"--batch_size={batch}", "--steps=1", "--save_freq=1", f"--output_dir={out}"]
        r = _torchrun(killable, nproc, args, out.parent)
        assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
        runs[nproc] = (out / "checkpoints" / "000001" / "pretrained_model", r.stdout + r.stderr)
    return runs


def test_two_processes_make_the_first_update_of_one_on_the_same_global_batch(first_updates):
    one, log_one = first_updates[1]
    two, log_two = first_updates[2]
    assert "Effective batch size: 8 x 1 = 8" in log_one, log_one[-2000:]
    assert "Effective batch size: 4 x 2 = 8" in log_two, log_two[-2000:]
    w1, w2 = load_file(one / "model.safetensors"), load_file(two / "model.safetensors")
    assert w1.keys() == w2.keys()
    worst = max(float((w1[k].double() - w2[k].double()).abs().max()) for k in w1)
    assert worst < 1e-5, f"largest weight difference after one update: {worst:.3g}"
    # The BatchNorm running statistics are the global batch's too (each rank's own would differ by ~1e-2).
    stats = [k for k in w1 if k.endswith(("running_mean", "running_var"))]
    assert stats and max(float((w1[k] - w2[k]).abs().max()) for k in stats) < 1e-5


def test_the_two_process_checkpoint_reloads_and_acts(first_updates, cubby_dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.policy.loading import load_policy

    root, repo_id = cubby_dataset
    frame = LeRobotDataset(repo_id, root=root)[0]
    policy, pre, post = load_policy(str(first_updates[2][0]))
    keys = ("observation.state", "observation.target", "observation.goal")
    batch = pre({k: frame[k][None] for k in (*keys, "observation.scene.cuboids", "observation.scene.cylinders")})
    action = post(policy.select_action(batch))
    assert action.shape == (1, 7) and torch.isfinite(action).all()
    q = np.asarray(frame["observation.state"])
    assert np.abs(action[0].numpy() - q).max() < 0.5  # a step, not a jump


def _finetune_on_two(killable, args: list[str], cwd: Path):
    import os

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    return killable([*cmd, "-m", "lerobot_avoid_everything.finetune", *args], env=env, cwd=cwd, timeout=600)


def _common(tiny_checkpoint, cubby_dataset, out: Path) -> list[str]:
    root, repo_id = cubby_dataset
    return [
        f"--policy.path={tiny_checkpoint}",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--output_dir={out}",
        "--batch_size=4",
        "--num_workers=0",
        "--validation_rollouts=8",
        "--policy.device=cpu",
        "--wandb.enable=false",
        "--policy.push_to_hub=false",
    ]


def _log(out: Path) -> list[dict]:
    import json

    return json.loads((out / "finetune_log.json").read_text())


def test_rope_on_two_processes_updates_together_and_saves_once(tiny_checkpoint, cubby_dataset, killable, tmp_path):
    import json

    out = tmp_path / "rope"
    args = ["--method=rope", "--steps=3", "--save_freq=3", "--rope.ratio=0.25", "--rope.horizon=20"]
    args += ["--rope.rollout_batch_size=16"]
    r = _finetune_on_two(killable, [*_common(tiny_checkpoint, cubby_dataset, out), *args], tmp_path)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    steps = [e for e in _log(out) if e["phase"] == "rope"]
    assert [e["step"] for e in steps] == [1, 2, 3]  # one log, by the main process: each update once
    assert all(e["corrections_in_batch"] == 1 and e["batch_size"] == 4 for e in steps)  # per process: 0.25 · 4
    assert [e["phase"] for e in _log(out)].count("validation") == 1
    state = json.loads((out / "finetune_state.json").read_text())
    assert state["num_processes"] == 2
    ckpt = out / "checkpoints" / "000003" / "pretrained_model"
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["000003", "last"]
    from lerobot_avoid_everything.policy.loading import load_policy

    load_policy(str(ckpt))


def test_dagger_on_two_processes_writes_each_round_once_and_both_train_on_it(
    tiny_checkpoint, cubby_dataset, killable, tmp_path
):
    import json

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = tmp_path / "dagger"
    args = ["--method=dagger", "--steps=4", "--dagger.rounds=2", "--dagger.expert=conservative"]
    args += ["--dagger.states_per_collision=3", "--dagger.rollouts_per_round=32", "--dagger.horizon=20"]
    args += ["--dagger.steps_per_round=2", "--dagger.expert_time_limit=0.2", "--dagger.workers=1"]
    r = _finetune_on_two(killable, [*_common(tiny_checkpoint, cubby_dataset, out), *args], tmp_path)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    log = _log(out)
    rounds = [e for e in log if e["phase"] == "dagger"]
    assert [e["round"] for e in rounds] == [0, 1]  # each round relabelled once, by one process
    assert all(e["relabelled_episodes"] > 0 for e in rounds)
    state = json.loads((out / "finetune_state.json").read_text())
    assert [Path(root).name for root, _ in state["dagger_datasets"]] == ["round_000", "round_001"]
    assert sorted(p.name for p in (out / "dagger").iterdir() if not p.name.startswith(".")) == [
        "round_000",
        "round_001",
    ]
    for (root, repo_id), e in zip(state["dagger_datasets"], rounds, strict=True):
        assert LeRobotDataset(repo_id, root=root).num_episodes == e["relabelled_episodes"]
    # Every process trained on every round written so far.
    assert [e["rounds_read"] for e in log if e["phase"] == "dagger_train"] == [[1, 1], [2, 2]]
    assert state["num_processes"] == 2
