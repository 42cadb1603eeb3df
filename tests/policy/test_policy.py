import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy
from lerobot_avoid_everything.robot import constants as C

ROOT = Path(__file__).resolve().parents[2]


def _batch(dataset, n=8) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, repo_id = dataset
    ds = LeRobotDataset(repo_id, root=root)
    loader = torch.utils.data.DataLoader(ds, batch_size=n, shuffle=False)
    return next(iter(loader))


def test_select_action_is_the_next_configuration(cubby_dataset, tiny_overrides, scene_policy):
    policy = scene_policy(**tiny_overrides, deterministic=True)
    batch = _batch(cubby_dataset)
    a = policy.select_action(batch)
    assert a.shape == (8, 7) and a.dtype == torch.float32
    step = (a - batch["observation.state"]).abs()
    assert 0 < step.max() < 0.2  # a step from the state of the head's initial scale, not a configuration anywhere
    torch.testing.assert_close(policy.select_action(batch), a, rtol=0, atol=0)  # deterministic mode
    assert policy.predict_action_chunk(batch).shape == (8, 1, 7)


def test_a_step_past_the_joint_limits_stops_at_the_limit(cubby_dataset, tiny_overrides, scene_policy):
    policy = scene_policy(**tiny_overrides, deterministic=True, guard=False)  # the network's own clamp
    with torch.no_grad():
        policy.model.head.bias.fill_(100.0)  # every joint asked to move far in the + direction
    batch = _batch(cubby_dataset)
    upper = torch.as_tensor(C.JOINT_LIMITS_UPPER, dtype=torch.float32)
    at_limit = dict(batch, **{"observation.state": upper.expand(8, 7).clone()})
    torch.testing.assert_close(policy.select_action(at_limit), upper.expand(8, 7), rtol=0, atol=1e-6)
    inside = policy.select_action(batch)
    assert (inside > batch["observation.state"]).all() and (inside <= upper + 1e-6).all()


def test_forward_returns_the_paper_loss(cubby_dataset, tiny_overrides, scene_policy):
    policy = scene_policy(**tiny_overrides)
    policy.train()
    loss, info = policy(_batch(cubby_dataset))
    assert set(info) == {"bc", "collision", "position_error_cm"}
    assert all(isinstance(v, float) for v in info.values())
    assert loss.item() == pytest.approx(info["bc"] + 5.0 * info["collision"], rel=1e-5)
    loss.backward()
    grads = [p.grad for p in policy.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)


def test_collision_term_is_the_hinge_against_the_scene(cubby_dataset, tiny_overrides, scene_policy):
    policy = scene_policy(**tiny_overrides, input_noise_std=0.0)
    policy.train()
    batch = _batch(cubby_dataset, 4)
    # A box swallowing the whole arm: every loss point is deep inside, the hinge is large.
    cub = torch.zeros_like(batch["observation.scene.cuboids"])
    cub[:, 0] = torch.tensor([0.0, 0.0, 0.5, 1, 0, 0, 0, 3.0, 3.0, 3.0])
    _, inside = policy(
        {
            **batch,
            "observation.scene.cuboids": cub,
            "observation.scene.cylinders": torch.zeros_like(batch["observation.scene.cylinders"]),
        }
    )
    cub[:, 0, :3] = torch.tensor([3.0, 3.0, 0.5])  # beyond the arm's reach: no point within the 3 cm margin
    _, far = policy({**batch, "observation.scene.cuboids": cub})
    assert inside["collision"] > 0.3
    assert far["collision"] == 0.0


def test_point_cloud_input_path(cubby_dataset, tiny_overrides, scene_policy):
    policy = scene_policy(cloud_points=300, deterministic=True, **tiny_overrides)
    batch = _batch(cubby_dataset, 2)

    def act(cloud):
        obs = {k: batch[k] for k in ("observation.state", "observation.target", "observation.goal")}
        return policy.select_action({**obs, "observation.environment_state": cloud})

    cloud = torch.rand(2, 300, 3)  # a cube of obstacle points in front of the robot
    out = act(cloud)
    assert out.shape == (2, 7)
    torch.testing.assert_close(act(cloud), out, rtol=0, atol=0)
    # The obstacles are read: moving them changes the action, an untouched cloud does not.
    moved = act(cloud + torch.tensor([0.0, 0.6, 0.3]))
    assert (moved - out).abs().max() > 1e-5


def test_bad_batches_are_named(cubby_dataset, tiny_overrides, scene_policy):
    policy = scene_policy(**tiny_overrides)
    batch = _batch(cubby_dataset, 2)
    with pytest.raises(KeyError, match="observation.target"):
        policy.select_action({k: v for k, v in batch.items() if k != "observation.target"})
    with pytest.raises(KeyError, match="observation.goal"):
        policy.select_action({k: v for k, v in batch.items() if k != "observation.goal"})
    with pytest.raises(ValueError, match="observation.scene.cuboids"):
        policy.select_action({**batch, "observation.scene.cuboids": torch.zeros(2, 40, 9)})
    with pytest.raises(ValueError, match="observation.state"):
        policy.select_action({**batch, "observation.state": torch.zeros(2, 6)})
    for dtype in (torch.bool, torch.complex64, torch.int64):  # the dtype is named before any range is checked
        with pytest.raises(ValueError, match=r"`observation.state` must be a floating-point tensor"):
            policy.select_action({**batch, "observation.state": torch.ones(2, 7, dtype=dtype)})
    with pytest.raises(KeyError, match="action"):
        policy.train()
        policy({k: v for k, v in batch.items() if k != "action"})
    with pytest.raises(ValueError, match="n_heads"):
        AvoidEverythingConfig(dim_model=30, n_heads=4)


def test_meaningless_inputs_are_refused_with_the_key_named(cubby_dataset, tiny_overrides, scene_policy):
    policy = scene_policy(**tiny_overrides, deterministic=True)
    batch = {k: v for k, v in _batch(cubby_dataset, 2).items() if isinstance(v, torch.Tensor)}
    no_rotation = batch["observation.target"].clone()
    no_rotation[1, 3:] = 0.0
    with pytest.raises(ValueError, match=r"observation.target.*zero norm.*\[1\]"):
        policy.select_action({**batch, "observation.target": no_rotation})
    with pytest.raises(ValueError, match="different batch sizes"):
        policy.select_action({**batch, "observation.state": batch["observation.state"][:1]})
    far = batch["observation.target"].clone()
    far[0, 0] = 1e6
    with pytest.raises(ValueError, match=r"observation.target.*1e\+06 m"):
        policy.select_action({**batch, "observation.target": far})
    cloud_only = {k: batch[k] for k in ("observation.state", "observation.target", "observation.goal")}
    with pytest.raises(ValueError, match="empty obstacle cloud"):
        policy.select_action({**cloud_only, "observation.environment_state": torch.zeros(2, 0, 3)})
    with pytest.raises(ValueError, match="observation.environment_state.*m from the robot base"):
        policy.select_action({**cloud_only, "observation.environment_state": torch.full((2, 50, 3), 40.0)})


def _write_two_episodes(root, repo_id: str, nan_at: tuple[int, int] | None = None):
    """A two-episode tabletop dataset by the writer; `nan_at` (frame, joint) puts a NaN in the second's states."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    from lerobot_avoid_everything.data.writer import Episode, write_dataset

    traj = np.linspace(C.NEUTRAL_CONFIG, C.NEUTRAL_CONFIG + 0.1, 6)
    bad = traj.copy()
    if nan_at is not None:
        bad[nan_at] = np.nan
    target = np.array([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0])
    box = np.array([[0.6, 0.0, 0.2, 1, 0, 0, 0, 0.2, 0.2, 0.2]])
    episodes = [Episode(t, target, box, np.zeros((0, 9)), "tabletop/test") for t in (traj, bad)]
    write_dataset(root, repo_id, episodes, 18, 40, 16, progress=False)
    return LeRobotDatasetMetadata(repo_id, root=root)


def test_a_dataset_with_a_non_finite_value_is_refused_when_training_starts(tmp_path, tiny_overrides, scene_policy):
    meta = _write_two_episodes(tmp_path / "ds", "local/nan", nan_at=(3, 2))
    with pytest.raises(ValueError, match=r"`action` is not finite at episode 1, frame 2"):
        scene_policy(dataset_meta=meta, **tiny_overrides)


def test_a_nan_frame_the_statistics_do_not_show_is_refused(tmp_path, tiny_overrides, scene_policy):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    root = tmp_path / "ds"
    _write_two_episodes(root, "local/nan", nan_at=(4, 1))
    # Statistics computed on a sample (or by another tool) need not see the NaN frame: make them finite.
    stats_path = root / "meta" / "stats.json"
    stats = json.loads(stats_path.read_text().replace("NaN", "0.0"))
    stats_path.write_text(json.dumps(stats))
    meta = LeRobotDatasetMetadata("local/nan", root=root)
    assert all(np.isfinite(np.asarray(v["mean"], dtype=float)).all() for v in meta.stats.values() if "mean" in v)
    with pytest.raises(ValueError, match=r"`action` is not finite at episode 1, frame 3"):
        scene_policy(dataset_meta=meta, **tiny_overrides)


def test_a_data_file_edited_after_the_write_is_read_again(tmp_path, tiny_overrides, scene_policy):
    """The writer records that it wrote finite values; training skips only the files unchanged since."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    from lerobot_avoid_everything.data.writer import MARKER

    root = tmp_path / "ds"
    meta = _write_two_episodes(root, "local/edited")
    assert json.loads((root / "meta" / MARKER).read_text())["frames_finite"] is True
    scene_policy(dataset_meta=meta, **tiny_overrides)  # finite and unchanged: accepted
    (path,) = sorted((root / "data").rglob("*.parquet"))
    table = pq.read_table(path)
    states = table["observation.state"].to_pylist()
    states[7][2] = float("nan")
    column = table.schema.get_field_index("observation.state")
    table = table.set_column(column, "observation.state", pa.array(states, type=table.schema.field(column).type))
    pq.write_table(table, path)
    with pytest.raises(ValueError, match=r"`observation.state` is not finite at episode 1, frame 1"):
        scene_policy(dataset_meta=LeRobotDatasetMetadata("local/edited", root=root), **tiny_overrides)


def test_joint_values_past_the_limits_and_impossible_sizes_are_refused(cubby_dataset, tiny_overrides, scene_policy):
    policy = scene_policy(**tiny_overrides, deterministic=True)
    batch = {k: v for k, v in _batch(cubby_dataset, 2).items() if isinstance(v, torch.Tensor)}
    for key, past in (("observation.state", 1.0), ("observation.state", 1e6), ("observation.goal", 1.0)):
        q = batch[key].clone()
        q[1, 3] = float(C.JOINT_LIMITS_UPPER[3]) + past
        with pytest.raises(ValueError, match=rf"`{key}` row 1 joint 4 .* outside its limits"):
            policy.select_action({**batch, key: q})
    for size in (1e6, -0.1):
        cub = batch["observation.scene.cuboids"].clone()
        cub[0, 0, 7] = size
        with pytest.raises(ValueError, match=r"`observation.scene.cuboids` holds an obstacle size"):
            policy.select_action({**batch, "observation.scene.cuboids": cub})
    action = batch["action"].clone()
    action[0, 0] = 1e3
    policy.train()
    with pytest.raises(ValueError, match=r"`action` row 0 joint 1"):
        policy({**batch, "action": action})
    # Within the tolerance (encoder noise, a rollout's clamping) is taken.
    q = batch["observation.state"].clone()
    q[0, 0] = float(C.JOINT_LIMITS_UPPER[0]) + 0.01
    policy.eval()
    assert torch.isfinite(policy.select_action({**batch, "observation.state": q})).all()


def test_encoder_checkpointing_gives_the_same_loss_and_gradients(cubby_dataset, tiny_overrides, scene_policy):
    batch = _batch(cubby_dataset, 4)
    results = []
    for checkpoint in (False, True):
        torch.manual_seed(0)
        policy = scene_policy(**tiny_overrides, checkpoint_point_encoder=checkpoint, input_noise_std=0.0)
        policy.train()
        torch.manual_seed(1)  # the same FPS starts and obstacle samples in both runs
        loss, _ = policy(batch)
        loss.backward()
        results.append((loss.detach(), [p.grad.clone() for p in policy.parameters()]))
    torch.testing.assert_close(results[0][0], results[1][0])
    for a, b in zip(results[0][1], results[1][1], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-7)


def test_eval_folds_batchnorm_without_changing_the_output(tiny_overrides, scene_policy):
    from lerobot_avoid_everything.policy.network import fold_batchnorm

    sa = scene_policy(**tiny_overrides).model.sa[1]
    for m in sa.mlp:  # non-trivial running statistics and affine parameters
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-1, 1), m.running_var.uniform_(0.5, 2), m.weight.data.uniform_(0.5, 2)
    sa.eval()
    x = torch.randn(50, sa.mlp[0].in_features)
    folded = fold_batchnorm(sa.mlp)
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in folded)
    torch.testing.assert_close(folded(x), sa.mlp(x), rtol=1e-4, atol=1e-5)


def test_set_abstraction_equals_the_grouped_mlp(tiny_overrides, scene_policy):
    """The first layer run per point and per centre, and the layers run once per distinct (centre, neighbour),
    give the MLP over every padded (neighbour feature ⊕ offset / r) row, the appendix's grouping: the same
    output in training and in eval, the same gradients, the same BatchNorm running statistics."""
    import copy

    from lerobot_avoid_everything.policy.network import ball_query, farthest_point_sample, gather_points

    torch.manual_seed(0)
    for layer, n_points in ((0, 300), (1, 300), (1, 40)):  # mostly padding, mostly full, every ball full
        sa = scene_policy(**tiny_overrides).model.sa[layer]
        reference = copy.deepcopy(sa)
        xyz = torch.rand(2, n_points, 3) * (1.2 if n_points > 100 else 0.1)
        feats = torch.randn(2, n_points, sa.mlp[0].in_features - 3, requires_grad=True)
        centres = gather_points(xyz, farthest_point_sample(xyz, round(n_points * sa.ratio)))
        nbr = ball_query(xyz, centres, sa.radius, sa.max_neighbors)
        distinct = (nbr[..., 1:] != nbr[..., :1]).sum().item() + nbr[..., 0].numel()
        assert 0 < distinct <= nbr.numel()
        for train in (True, False):
            sa.train(train), reference.train(train)
            offsets = (gather_points(xyz, nbr) - centres[:, :, None]) / sa.radius
            grouped = torch.cat([gather_points(feats, nbr), offsets], -1)
            expected = reference.mlp(grouped.reshape(-1, grouped.shape[-1])).reshape(*nbr.shape, -1).amax(dim=2)
            got_centres, got = sa(xyz, feats, random_start=False)
            torch.testing.assert_close(got_centres, centres)
            torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5)
            upstream = torch.randn_like(got)
            want = torch.autograd.grad((expected * upstream).sum(), [feats, *reference.parameters()])
            have = torch.autograd.grad((got * upstream).sum(), [feats, *sa.parameters()])
            for w, h in zip(want, have, strict=True):  # sums over ~1e3 rows: float32 rounding scales with them
                torch.testing.assert_close(h, w, rtol=1e-4, atol=2e-5 * w.abs().max().item())
        for w, h in zip(reference.buffers(), sa.buffers(), strict=True):
            torch.testing.assert_close(h, w, rtol=1e-5, atol=1e-6)


def test_the_last_layer_computes_only_the_action_token(tiny_overrides, scene_policy):
    """The network runs its last encoder layer for the action token alone (the head reads nothing else): the
    same output as the full layer's last row, in eval and in training (dropout off), with the same gradients."""
    from lerobot_avoid_everything.policy.network import _action_token_layer

    layer = scene_policy(**{**tiny_overrides, "dropout": 0.0}).model.transformer.layers[-1]
    torch.manual_seed(0)
    seq = torch.randn(3, 11, layer.linear1.in_features, requires_grad=True)
    for train in (False, True):
        layer.train(train)
        expected, got = layer(seq)[:, -1], _action_token_layer(layer, seq)
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
    upstream = torch.randn_like(got)
    params = [seq, *layer.parameters()]
    want = torch.autograd.grad((expected * upstream).sum(), params)
    have = torch.autograd.grad((got * upstream).sum(), params)
    for w, h in zip(want, have, strict=True):
        torch.testing.assert_close(h, w, rtol=1e-4, atol=1e-6)


def test_inference_copy_follows_the_weights(cubby_dataset, tiny_overrides, scene_policy):
    """select_action runs a frozen folded copy; it must give the model's own eval output and be rebuilt when the
    weights change (an optimiser step, a load). The guard is off: it may move a command of this untrained network."""
    policy = scene_policy(**tiny_overrides, deterministic=True, guard=False).eval()
    batch = _batch(cubby_dataset)
    with torch.enable_grad():  # the model itself, not the copy
        direct = policy.predict_action_chunk.__wrapped__(policy, batch)
    rng = torch.get_rng_state()
    torch.testing.assert_close(policy.select_action(batch), direct[:, 0], rtol=1e-5, atol=1e-6)
    # Building the copy draws nothing from the global RNG (a non-deterministic policy samples obstacles from it).
    assert torch.equal(torch.get_rng_state(), rng)
    before = policy.select_action(batch)
    with torch.no_grad():
        policy.model.head.bias.add_(0.5)
    assert (policy.select_action(batch) - before).abs().max() > 1e-3
    assert not any(k.startswith("_inference") for k in policy.state_dict())


def test_bf16_inference_stays_close_to_fp32(cubby_dataset, tiny_overrides, scene_policy):
    fp32 = scene_policy(**tiny_overrides, deterministic=True)
    bf16 = scene_policy(**tiny_overrides, deterministic=True, inference_precision="bfloat16")
    bf16.load_state_dict(fp32.state_dict())
    batch = _batch(cubby_dataset)
    a, b = fp32.select_action(batch), bf16.select_action(batch)
    assert b.dtype == torch.float32
    step = (a - batch["observation.state"]).abs().max()
    assert 0 < (a - b).abs().max() < 0.05 * step  # bf16 really ran, and moved the action by little
    with pytest.raises(ValueError, match="inference_precision"):
        AvoidEverythingConfig(inference_precision="fp16")


def test_parameter_count_of_the_paper_network(scene_policy):
    n = sum(p.numel() for p in scene_policy().parameters())
    assert 25.0e6 < n < 26.5e6  # the paper reports about 25.9 M


def test_lerobot_train_checkpoints_resume_and_reload(cubby_dataset, tiny_train_args, lerobot_cli, tmp_path):
    root, repo_id = cubby_dataset
    out = tmp_path / "run"
    common = [*tiny_train_args, "--log_freq=1"]
    r = lerobot_cli(
        "lerobot-train",
        [*common, "--steps=4", "--policy.guard=false", "--policy.camera_cloud_share=0.5", f"--output_dir={out}"],
    )
    assert r.returncode == 0, r.stderr[-3000:]
    ckpts = out / "checkpoints"
    assert (ckpts / "000002" / "pretrained_model" / "model.safetensors").exists()
    assert (ckpts / "000004" / "training_state").exists()
    config_path = ckpts / "last" / "pretrained_model" / "train_config.json"
    r = lerobot_cli("lerobot-train", [f"--config_path={config_path}", "--resume=true", "--steps=6"])
    assert r.returncode == 0, r.stderr[-3000:]
    assert (ckpts / "000006" / "pretrained_model" / "model.safetensors").exists()
    assert "Resuming" in r.stderr + r.stdout or "resum" in (r.stderr + r.stdout).lower()

    # `--policy.path` loads bit-exactly: the factory path LeRobot's scripts take.
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy

    path = ckpts / "000006" / "pretrained_model"
    cfg = PreTrainedConfig.from_pretrained(path)
    cfg.pretrained_path = path
    policy = make_policy(cfg, ds_meta=LeRobotDatasetMetadata(repo_id, root=root))
    saved = load_file(path / "model.safetensors")
    state = policy.state_dict()
    assert set(saved) <= set(state)
    for key, value in saved.items():
        assert torch.equal(state[key], value), key
    again = AvoidEverythingPolicy.from_pretrained(path)
    policy.config.deterministic = again.config.deterministic = True
    batch = _batch(cubby_dataset, 2)
    torch.testing.assert_close(policy.select_action(batch), again.select_action(batch), rtol=0, atol=0)
    assert again.config.goal_token and "model.goal_token.weight" in saved  # the goal token is saved and reloaded
    # `--policy.guard=false` is saved with the checkpoint and survives the resume; the default is on.
    assert json.loads((path / "config.json").read_text())["guard"] is False
    assert cfg.guard is False and again.config.guard is False and again.guard_results is None
    assert AvoidEverythingConfig().guard is True
    assert json.loads((path / "config.json").read_text())["camera_cloud_share"] == 0.5
    assert again.config.camera_cloud_share == 0.5 and AvoidEverythingConfig().camera_cloud_share == 0.0


def test_camera_clouds_replace_whole_surfaces_in_training_only(cubby_dataset, tiny_overrides, scene_policy):
    """`camera_cloud_share`: in training, that share of the obstacle clouds is a randomised camera's view (on the
    surfaces, covering less of them); at inference the cloud is the one the paper's sampler gives."""
    from lerobot_avoid_everything.geometry import scene_sdf

    batch = _batch(cubby_dataset, 4)
    cub, cyl = batch["observation.scene.cuboids"], batch["observation.scene.cylinders"]
    whole = scene_policy(**tiny_overrides, camera_cloud_share=0.0).train()
    camera = scene_policy(**tiny_overrides, camera_cloud_share=1.0).train()
    n = camera.config.num_obstacle_points
    torch.manual_seed(0)
    full = whole._obstacle_points(batch, 4, torch.float32)
    torch.manual_seed(0)
    views = camera._obstacle_points(batch, 4, torch.float32)
    assert views.shape == full.shape == (4, n, 3)
    assert scene_sdf(views, cub, cyl).abs().max() < 1e-4  # on the primitives
    # The camera faces the robot from x ≈ 2 m: surfaces facing −x (the cubby's back, toward the robot) are never
    # in its view, and the whole-surface sample puts points on them.

    def facing_away(cloud):
        e = 1e-4 * torch.eye(3)
        normal_x = (scene_sdf(cloud + e[0], cub, cyl) - scene_sdf(cloud - e[0], cub, cyl)) / 2e-4
        return (normal_x < -0.9).float().mean().item()

    assert facing_away(views) < 0.01 and facing_away(full) > 0.05, (facing_away(views), facing_away(full))
    # Inference never changes: the same deterministic cloud with or without the share.
    for p in (whole, camera):
        p.eval()
        p.config.deterministic = True
    torch.testing.assert_close(
        camera._obstacle_points(batch, 4, torch.float32),
        whole._obstacle_points(batch, 4, torch.float32),
        rtol=0,
        atol=0,
    )
    # Half and half trains: a finite loss and gradients.
    half = scene_policy(**tiny_overrides, camera_cloud_share=0.5).train()
    loss, _ = half(batch)
    loss.backward()
    assert torch.isfinite(loss) and all(torch.isfinite(q.grad).all() for q in half.parameters() if q.grad is not None)
    with pytest.raises(ValueError, match="camera_cloud_share"):
        AvoidEverythingConfig(camera_cloud_share=1.5)


def test_select_action_guards_the_network_and_predict_action_chunk_is_the_network_alone(
    cubby_dataset, tiny_overrides, scene_policy
):
    """Rows the guard finds clear keep the network's command; the others get a clear one (by the planner's
    checker of the row's own scene, the motion included) or the current configuration; `guard=false` is the
    network."""
    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
    from lerobot_avoid_everything.collision.guard import CLEAR, HELD

    policy = scene_policy(**tiny_overrides, deterministic=True).eval()
    with torch.no_grad():
        policy.model.head.bias.fill_(2.0)  # steps the size of the expert's
    batch = _batch(cubby_dataset)
    network = policy.predict_action_chunk(batch)[:, 0]
    # A box where the network sends the hand, in a padding row of every other scene: those commands collide.
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    hand = frame_pose(network.double())[:, :3, 3].float()
    cuboids = batch["observation.scene.cuboids"].clone()
    for i in range(0, 8, 2):
        free = int((cuboids[i] != 0).any(-1).sum())
        cuboids[i, free] = torch.tensor([*hand[i], 1, 0, 0, 0, 0.05, 0.05, 0.05])
    batch["observation.scene.cuboids"] = cuboids
    network = policy.predict_action_chunk(batch)[:, 0]
    guarded = policy.select_action(batch)
    results = policy.guard_results
    assert len(results) == 8 and sum(r.status != CLEAR for r in results) >= 3
    state = batch["observation.state"]
    for i, r in enumerate(results):
        if r.status == CLEAR:
            torch.testing.assert_close(guarded[i], network[i], rtol=0, atol=0)
            continue
        q, out = state[i].double().numpy(), guarded[i].double().numpy()
        if r.status == HELD:
            torch.testing.assert_close(guarded[i], state[i], rtol=0, atol=0)
            continue
        checker = PlannerCollisionChecker(
            batch["observation.scene.cuboids"][i].double().numpy(),
            batch["observation.scene.cylinders"][i].double().numpy(),
        )
        assert checker.is_valid(out) and checker.motion_valid(q, out, 0.01), r
    policy.config.guard = False
    torch.testing.assert_close(policy.select_action(batch), network, rtol=0, atol=0)
    assert policy.guard_results is None


def test_the_goal_token_reads_the_goal(cubby_dataset, tiny_overrides, scene_policy):
    """The default model reads `observation.goal`: another goal gives another step; the model without the
    token ignores it and keeps the state dict the appendix's model had before there was one."""
    batch = _batch(cubby_dataset, 2)
    policy = scene_policy(deterministic=True, **tiny_overrides)
    torch.nn.init.normal_(policy.model.goal_token.weight, std=0.5)  # an untrained head is nearly blind
    out = policy.select_action(batch)
    other = policy.select_action({**batch, "observation.goal": torch.as_tensor(C.NEUTRAL_CONFIG).float().expand(2, 7)})
    assert (other - out).abs().max() > 1e-5
    without = scene_policy(deterministic=True, goal_token=False, **tiny_overrides)
    assert not any("goal" in k for k in without.state_dict())
    assert without.model.token_type.num_embeddings == 4
    plain = {k: v for k, v in batch.items() if k != "observation.goal"}
    torch.testing.assert_close(without.select_action(plain), without.select_action(batch), rtol=0, atol=0)


def test_a_dataset_without_goals_is_refused_with_how_to_rebuild(tiny_overrides):
    from lerobot.configs.types import FeatureType, PolicyFeature

    features = {
        k: PolicyFeature(FeatureType.STATE, s)
        for k, s in {
            "observation.state": (7,),
            "observation.target": (7,),
            "observation.scene.cuboids": (40, 10),
            "observation.scene.cylinders": (16, 9),
        }.items()
    }
    cfg = AvoidEverythingConfig(
        input_features=features, output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))}
    )
    with pytest.raises(ValueError, match=r"observation.goal.*dataset_builders.generate.*--policy.goal_token=false"):
        AvoidEverythingPolicy(cfg)
    cfg.goal_token = False
    AvoidEverythingPolicy(cfg)  # the appendix's inputs suffice without the token
