import json

import numpy as np
import pytest
import torch
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_avoid_everything.collision.batched import sphere_clearances
from lerobot_avoid_everything.contract import OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
from lerobot_avoid_everything.finetune.rope import (
    PROGRESS_TOLERANCE,
    RopeBuffers,
    RopeConfig,
    correct_configurations,
)
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.kinematics import frame_pose
from lerobot_avoid_everything.task import pose_errors_batched

FINETUNE = "lerobot_avoid_everything.finetune"


def _box_scene(centre, size) -> tuple[torch.Tensor, torch.Tensor]:
    cub = torch.zeros(1, 40, 10, dtype=torch.float64)
    cub[0, 0] = torch.tensor([*centre, 1, 0, 0, 0, *size], dtype=torch.float64)
    return cub, torch.zeros(1, 16, 9, dtype=torch.float64)


def test_correction_clears_a_shallow_collision_and_gives_up_on_a_deep_one():
    q = torch.as_tensor(C.NEUTRAL_CONFIG, dtype=torch.float64)[None]
    hand = frame_pose(q, C.EEF_FRAME)[0, :3, 3]
    # A thin plate grazing the hand from below: a shallow collision.
    cub, cyl = _box_scene([hand[0].item(), hand[1].item(), hand[2].item() - 0.005], [0.3, 0.3, 0.02])
    assert sphere_clearances(q, cub, cyl).min() < 0
    cfg = RopeConfig()
    fixed, ok = correct_configurations(q, cub, cyl, cfg)
    assert bool(ok[0]) and sphere_clearances(fixed, cub, cyl).min() >= cfg.clearance
    assert (fixed - q).abs().max() < 0.3  # a nearby configuration, not a jump across the space
    assert bool(C.within_limits(fixed).all())
    # A box swallowing the arm: deeper than `max_penetration`, no correction.
    cub, cyl = _box_scene([0.3, 0.0, 0.5], [0.8, 0.8, 0.8])
    _, ok = correct_configurations(q, cub, cyl, cfg)
    assert not bool(ok[0])


def test_a_correction_that_keeps_progress_clears_without_backing_off():
    """A plate grazing the hand from below: the hinge alone lifts the hand back, away from a target down past the
    plate's edge; `correction_keeps_progress` clears it as well, no farther from the target. Where only a
    retreat clears (the target straight below the plate), it makes no correction rather than teach one."""
    q = torch.tensor(C.NEUTRAL_CONFIG, dtype=torch.float64)[None]  # a copy: `as_tensor` would share the constant
    q[0, 1] += 0.15  # the shoulder forward: the hand lower, its fingers over the plate
    hand = frame_pose(q, C.EEF_FRAME)[0, :3, 3]
    cub, cyl = _box_scene((hand - torch.tensor([0.0, 0.0, 0.005], dtype=torch.float64)).tolist(), [0.3, 0.3, 0.02])
    assert sphere_clearances(q, cub, cyl).min() < 0
    for offset, reachable in (([0.15, 0.0, -0.15], True), ([0.0, 0.0, -0.2], False)):
        target = torch.cat([hand + torch.tensor(offset, dtype=torch.float64), torch.tensor([1.0, 0, 0, 0])])[None]
        before = pose_errors_batched(q, target)[0]
        plain, ok = correct_configurations(q, cub, cyl, RopeConfig(), target=target)
        assert bool(ok[0]) and pose_errors_batched(plain, target)[0] > before + 0.005
        cfg = RopeConfig(correction_keeps_progress=True)
        fixed, ok = correct_configurations(q, cub, cyl, cfg, target=target)
        assert bool(ok[0]) == reachable
        if reachable:
            assert sphere_clearances(fixed, cub, cyl).min() >= cfg.clearance
            assert pose_errors_batched(fixed, target)[0] <= before + PROGRESS_TOLERANCE
    with pytest.raises(ValueError, match="target"):
        correct_configurations(q, cub, cyl, RopeConfig(correction_keeps_progress=True))


def _sample(n: int, value: float) -> dict:
    return {
        OBS_STATE: torch.full((n, 7), value),
        ACTION: torch.full((n, 7), value),
        OBS_TARGET: torch.zeros(n, 7),
        OBS_GOAL: torch.full((n, 7), value),
        OBS_SCENE_CUBOIDS: torch.zeros(n, 40, 10),
        OBS_SCENE_CYLINDERS: torch.zeros(n, 16, 9),
    }


@pytest.mark.parametrize("ratio", [0.0, 0.2, 0.5])
def test_batches_hold_the_correction_ratio(ratio):
    buffers = RopeBuffers(RopeConfig(ratio=ratio))
    for k, v in _sample(7, 1.0).items():  # corrections are marked with 1.0, free samples with 0.0
        buffers.corrected[k].append(v)
    for k, v in _sample(20, 0.0).items():
        buffers.free[k].append(v)
    assert buffers.ready(10)
    batch = buffers.pop_batch(10)
    n_corr = round(ratio * 10)
    assert int(batch["is_correction"].sum()) == n_corr
    assert int((batch[ACTION][:, 0] == 1.0).sum()) == n_corr
    assert len(buffers) == 27 - 10  # popped, not copied


def _log(out) -> list[dict]:
    return json.loads((out / "finetune_log.json").read_text())


def test_rope_finetunes_resumes_and_loads_in_lerobot_eval(
    tiny_checkpoint, cubby_dataset, lerobot_cli, run_module, tmp_path
):
    root, repo_id = cubby_dataset
    out = tmp_path / "rope"
    common = [
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--output_dir={out}",
        "--batch_size=8",
        "--save_freq=2",
        "--method=rope",
        "--rope.ratio=0.25",
        "--rope.horizon=20",
        "--rope.rollout_batch_size=32",
        "--rope.correction_keeps_progress=true",  # not the default: the CLI carries it through a resume
        "--rope.rollout_families=cubby",  # the loop reads each batch's families (all rolled out here)
        "--policy.device=cpu",
        "--wandb.enable=false",
        "--policy.push_to_hub=false",
    ]
    r = run_module(FINETUNE, [f"--policy.path={tiny_checkpoint}", "--steps=3", *common], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    steps = [e for e in _log(out) if e["phase"] == "rope"]
    assert len(steps) == 3
    assert all(e["corrections_in_batch"] == 2 and e["batch_size"] == 8 for e in steps)  # r · b = 0.25 · 8
    assert steps[-1]["corrected"] > 0 and steps[-1]["collided"] >= steps[-1]["corrected"]
    assert (out / "checkpoints" / "000003" / "pretrained_model" / "model.safetensors").exists()

    # Resume from the last checkpoint and go on to step 5.
    config_path = out / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    saved_rope = json.loads(config_path.read_text())["rope"]
    assert saved_rope["correction_keeps_progress"] is True and saved_rope["rollout_families"] == "cubby"
    r = run_module(FINETUNE, [f"--config_path={config_path}", "--resume=true", "--steps=5"], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    # The log goes on from the checkpoint's: the first run's updates are kept, none is logged twice.
    assert [e["step"] for e in _log(out) if e["phase"] == "rope"] == [1, 2, 3, 4, 5]

    ev = tmp_path / "eval"
    r = lerobot_cli(
        "lerobot-eval",
        [
            f"--policy.path={out / 'checkpoints' / 'last' / 'pretrained_model'}",
            "--env.type=avoid_everything",
            "--env.task=cubby",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={ev}",
        ],
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((ev / "eval_info.json").read_text())["overall"]["n_episodes"] == 1


def test_conservative_dagger_relabels_collisions_into_a_reusable_dataset(
    tiny_checkpoint, cubby_dataset, run_module, tmp_path
):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

    root, repo_id = cubby_dataset
    out = tmp_path / "dagger"
    r = run_module(
        FINETUNE,
        [
            f"--policy.path={tiny_checkpoint}",
            f"--dataset.repo_id={repo_id}",
            f"--dataset.root={root}",
            f"--output_dir={out}",
            "--batch_size=8",
            "--steps=2",
            "--method=dagger",
            "--dagger.expert=conservative",
            "--dagger.states_per_collision=3",
            "--dagger.rollouts_per_round=32",
            "--dagger.horizon=20",
            "--dagger.steps_per_round=2",
            "--dagger.expert_time_limit=0.2",
            "--dagger.workers=2",
            "--policy.device=cpu",
            "--wandb.enable=false",
            "--policy.push_to_hub=false",
        ],
        tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (round_log,) = [e for e in _log(out) if e["phase"] == "dagger"]
    assert round_log["collided"] > 0 and round_log["expert_queries"] >= round_log["collided"]
    # The 2 cm expert answers from the states before a collision, which lie inside its margin.
    assert round_log["relabelled_episodes"] > 0 and round_log["answered_from_inside_margin"] > 0
    state = json.loads((out / "finetune_state.json").read_text())
    assert 0 < state["expert_time_share"] <= 1
    ((rel_root, rel_repo),) = state["dagger_datasets"]
    relabelled = LeRobotDataset(rel_repo, root=rel_root)
    original = LeRobotDataset(repo_id, root=root)
    assert relabelled.num_episodes == round_log["relabelled_episodes"]
    for key in ("observation.state", "observation.target", "observation.goal", "observation.scene.cuboids", "action"):
        assert relabelled.meta.features[key] == original.meta.features[key]
    frame = relabelled[0]
    assert np.isfinite(frame["action"].numpy()).all()
    # The expert planned to the goal the rollout was handed (its episode's, chosen once per target), and every
    # relabelled trajectory ends there.
    from lerobot_avoid_everything.data.frames import read_frames

    ours, theirs = read_frames(rel_root), read_frames(root)
    episode_goals = np.unique(theirs["observation.goal"], axis=0)
    for e in np.unique(ours["episode_index"]):
        rows = np.flatnonzero(ours["episode_index"] == e)
        goal = ours["observation.goal"][rows[0]]
        assert np.abs(episode_goals - goal).max(axis=1).min() < 1e-6
        np.testing.assert_allclose(ours["observation.state"][rows[-1]], goal, atol=1e-5)
    # The relabelled data was trained on: the fine-tuned weights moved away from the pretrained ones.
    tuned = AvoidEverythingPolicy.from_pretrained(out / "checkpoints" / "last" / "pretrained_model").state_dict()
    pretrained = AvoidEverythingPolicy.from_pretrained(tiny_checkpoint).state_dict()
    assert any(not torch.equal(tuned[k], pretrained[k]) for k in pretrained if pretrained[k].is_floating_point())


def test_finetune_needs_a_checkpoint(cubby_dataset, run_module, tmp_path):
    root, repo_id = cubby_dataset
    r = run_module(
        FINETUNE,
        [
            "--policy.type=avoid_everything",
            f"--dataset.repo_id={repo_id}",
            f"--dataset.root={root}",
            f"--output_dir={tmp_path / 'x'}",
            "--policy.push_to_hub=false",
        ],
        tmp_path,
    )
    assert r.returncode != 0 and "policy.path" in r.stderr


def test_rope_rollouts_are_the_network_alone_whatever_the_guard_setting(cubby_dataset, tiny_overrides, scene_policy):
    """A box where the network sends the hand: ROPE's rollout walks into it with the guard on in the config
    (the collisions are what it learns from), exactly as with the guard off."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.finetune.rope import rollout

    root, repo_id = cubby_dataset
    batch = next(iter(torch.utils.data.DataLoader(LeRobotDataset(repo_id, root=root), batch_size=4)))
    policy = scene_policy(**tiny_overrides, deterministic=True, guard=True).eval()
    with torch.no_grad():
        policy.model.head.bias.fill_(2.0)
    first = policy.predict_action_chunk(batch)[:, 0]
    hand = frame_pose(first.double())[:, :3, 3].float()
    cuboids = batch[OBS_SCENE_CUBOIDS].clone()
    for i in range(4):
        cuboids[i, int((cuboids[i] != 0).any(-1).sum())] = torch.tensor([*hand[i], 1, 0, 0, 0, 0.05, 0.05, 0.05])
    batch[OBS_SCENE_CUBOIDS] = cuboids
    guarded_config = rollout(policy, batch, 3)
    policy.config.guard = False
    network = rollout(policy, batch, 3)
    assert guarded_config["collided"].all()
    for key in ("states", "steps", "collided", "reached"):
        assert torch.equal(guarded_config[key], network[key]), key


def _graze(batch: dict, policy) -> None:
    """Give each scene of `batch` a 2 cm box centred 2 cm below where `policy` sends the hand: every rollout's
    first step grazes it, shallowly enough to be corrected."""
    with torch.no_grad():
        policy.model.head.bias.fill_(2.0)
        hand = frame_pose(policy.predict_action_chunk(batch)[:, 0].double())[:, :3, 3].float()
    cuboids = batch[OBS_SCENE_CUBOIDS].clone()
    for i in range(len(cuboids)):
        cuboids[i, int((cuboids[i] != 0).any(-1).sum())] = torch.tensor(
            [hand[i, 0], hand[i, 1], hand[i, 2] - 0.02, 1, 0, 0, 0, 0.02, 0.02, 0.02]
        )
    batch[OBS_SCENE_CUBOIDS] = cuboids


@pytest.mark.parametrize("keep", [False, True])
def test_collided_samples_are_imitated_only_when_kept(cubby_dataset, tiny_overrides, scene_policy, keep):
    """A box where the network sends the hand: every rollout collides and is corrected; Algorithm 1 then keeps
    none of their dataset samples for imitation, `keep_collided_samples` keeps each, its expert action intact."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.finetune.rope import sample_keys

    root, repo_id = cubby_dataset
    ds = LeRobotDataset(repo_id, root=root)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    policy = scene_policy(**tiny_overrides, deterministic=True, guard=False).eval()
    _graze(batch, policy)
    buffers = RopeBuffers(RopeConfig(keep_collided_samples=keep), sample_keys(ds.meta.features))
    buffers.collect(policy, batch)
    assert buffers.stats["collided"] == 4 and buffers.stats["corrected"] >= 1
    assert buffers._size(buffers.corrected) == buffers.stats["corrected"]
    if keep:
        torch.testing.assert_close(torch.cat(buffers.free[ACTION]), batch[ACTION].float())
    else:
        assert buffers._size(buffers.free) == 0


def test_only_the_rollout_families_are_rolled_out_the_others_imitated_as_they_are(
    cubby_dataset, tiny_overrides, scene_policy, tiny_checkpoint, run_module, tmp_path
):
    """With `rollout_families`, a batch's samples of other families are never rolled out nor corrected: they go to
    the imitation part with their expert action, while the named family's samples collide and are corrected. A
    family the dataset lacks is refused before any rollout, naming the flag."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.finetune.rope import rollout, sample_keys

    with pytest.raises(ValueError, match="rollout_families"):
        RopeConfig(rollout_families="cubby,kitchen")
    cfg = RopeConfig(rollout_families="cubby,tabletop")
    assert cfg.rolled_out(["cubby/neutral-goal", "dresser/task-oriented", "tabletop/neutral-start"]).tolist() == [
        True,
        False,
        True,
    ]
    assert RopeConfig().rolled_out(["dresser/neutral-goal"]) is None

    root, repo_id = cubby_dataset
    ds = LeRobotDataset(repo_id, root=root)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    policy = scene_policy(**tiny_overrides, deterministic=True, guard=False).eval()
    _graze(batch, policy)
    assert all(t.startswith("cubby/") for t in batch["task"])
    batch["task"] = ["cubby/x", "dresser/x", "cubby/x", "merged_cubby/x"]  # two samples of other families
    buffers = RopeBuffers(cfg, sample_keys(ds.meta.features))
    rolled = cfg.rolled_out(batch["task"])
    buffers.collect(policy, batch, None, rolled)
    assert buffers.stats["rollouts"] == 2 and buffers.stats["collided"] == 2, buffers.stats
    assert buffers.stats["imitated_unrolled"] == 2 and buffers.stats["corrected"] >= 1
    torch.testing.assert_close(torch.cat(buffers.free[ACTION]), batch[ACTION][~rolled].float())
    alone = rollout(policy, {k: v[rolled] for k, v in batch.items() if k in buffers.keys}, cfg.horizon)
    before_hit = alone["states"][torch.arange(2), alone["steps"] - 1]
    for q in torch.cat(buffers.corrected[OBS_STATE]):  # each the state before a rolled sample's collision
        assert any(torch.equal(q, p) for p in before_hit)

    r = run_module(
        FINETUNE,
        [
            f"--policy.path={tiny_checkpoint}",
            f"--dataset.repo_id={repo_id}",
            f"--dataset.root={root}",
            f"--output_dir={tmp_path / 'x'}",
            "--rope.rollout_families=dresser",
            "--policy.device=cpu",
            "--wandb.enable=false",
            "--policy.push_to_hub=false",
        ],
        tmp_path,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "error: --rope.rollout_families 'dresser'" in r.stderr and "['cubby']" in r.stderr, r.stderr[-2000:]


@pytest.mark.parametrize("share", [0.0, 1.0])
def test_camera_share_rollouts_read_only_what_the_camera_sees(cubby_dataset, tiny_overrides, scene_policy, share):
    """With `camera_cloud_share` = 1 every rollout's network reads the randomised camera's view of its scene: a box
    hidden behind a wall between it and the camera is absent from what the network reads. At 0 the network reads
    the primitives (every surface, the box included)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.constants import OBS_ENV_STATE

    from lerobot_avoid_everything.finetune.rope import rollout
    from lerobot_avoid_everything.geometry.sdf import scene_sdf

    root, repo_id = cubby_dataset
    batch = next(iter(torch.utils.data.DataLoader(LeRobotDataset(repo_id, root=root), batch_size=4)))
    cub = torch.zeros(4, 40, 10)
    cub[:, 0] = torch.tensor([0.6, 0.0, 0.3, 1, 0, 0, 0, 0.1, 0.1, 0.1])  # hidden box
    cub[:, 1] = torch.tensor([1.2, 0.0, 0.4, 1, 0, 0, 0, 0.02, 1.2, 1.2])  # wall facing the camera (x = 2 m)
    batch[OBS_SCENE_CUBOIDS], batch[OBS_SCENE_CYLINDERS] = cub, torch.zeros(4, 16, 9)
    policy = scene_policy(**tiny_overrides, camera_cloud_share=share).eval()
    read = []
    predict = policy.predict_action_chunk
    policy.predict_action_chunk = lambda b: read.append(b) or predict(b)
    out = rollout(policy, batch, 2)
    assert out["steps"].min() >= 1 and read
    if share == 0:
        assert all(OBS_ENV_STATE not in b for b in read)
        return
    assert all(OBS_ENV_STATE in b for b in read)
    clouds = torch.cat([b[OBS_ENV_STATE] for b in read]).double()
    no_cylinders = torch.zeros(len(clouds), 0, 9, dtype=torch.float64)
    to_box = scene_sdf(clouds, cub[:1, :1].double().expand(len(clouds), -1, -1), no_cylinders)
    to_wall = scene_sdf(clouds, cub[:1, 1:2].double().expand(len(clouds), -1, -1), no_cylinders)
    assert bool((to_wall.abs() < 1e-4).all()) and bool((to_box.abs() > 0.05).all())


def test_rollouts_can_be_handed_the_goal_a_test_would_hand(cubby_dataset, tiny_overrides, scene_policy, tmp_path):
    """`episode_goals` gives each episode the goal `task.choose_goal` gives its problem: on data planned to the
    default rule, the recorded goals. Handed another rule's goals, the rollouts read them and the corrections
    carry them, while the samples kept for imitation keep the goal their expert action was planned to."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.finetune.rope import episode_goals, sample_keys

    root, repo_id = cubby_dataset
    ds = LeRobotDataset(repo_id, root=root)
    recorded = torch.stack([ds[int(i)][OBS_GOAL] for i in ds.meta.episodes["dataset_from_index"]])
    torch.testing.assert_close(episode_goals(root, "least_blocked"), recorded, atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="rollout_goal_rule"):
        RopeConfig(rollout_goal_rule="farthest")
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"features": {OBS_STATE: {}}}))
    with pytest.raises(ValueError, match=OBS_GOAL):  # a dataset built before goals were recorded
        episode_goals(tmp_path, "least_blocked")

    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    handed = batch[OBS_GOAL] + 0.01  # a goal unlike the data's
    policy = scene_policy(**tiny_overrides, deterministic=True, guard=False).eval()
    with torch.no_grad():
        policy.model.head.bias.fill_(2.0)
        hand = frame_pose(policy.predict_action_chunk({**batch, OBS_GOAL: handed})[:, 0].double())[:, :3, 3].float()
    cuboids = batch[OBS_SCENE_CUBOIDS].clone()
    for i in range(4):  # a shallow graze: a 2 cm box centred 2 cm below the hand
        cuboids[i, int((cuboids[i] != 0).any(-1).sum())] = torch.tensor(
            [hand[i, 0], hand[i, 1], hand[i, 2] - 0.02, 1, 0, 0, 0, 0.02, 0.02, 0.02]
        )
    batch[OBS_SCENE_CUBOIDS] = cuboids
    read = []
    predict = policy.predict_action_chunk
    policy.predict_action_chunk = lambda b: read.append(b[OBS_GOAL].clone()) or predict(b)
    buffers = RopeBuffers(RopeConfig(keep_collided_samples=True), sample_keys(ds.meta.features))
    buffers.collect(policy, batch, handed)
    assert read and all(any(torch.equal(g, h) for h in handed) for r in read for g in r)
    assert buffers.stats["corrected"] >= 1, buffers.stats
    for g in torch.cat(buffers.corrected[OBS_GOAL]):
        assert any(torch.allclose(g, h) for h in handed) and not any(torch.allclose(g, d) for d in batch[OBS_GOAL])
    torch.testing.assert_close(torch.cat(buffers.free[OBS_GOAL]), batch[OBS_GOAL].float())
