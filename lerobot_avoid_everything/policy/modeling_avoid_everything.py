"""`AvoidEverythingPolicy`: the Mπformer (Fishman et al., "Avoid Everything", CoRL 2024) as a LeRobot policy.

The policy builds its own point cloud on the batch's device from the data contract (see the configuration's
docstring for the keys): robot points by forward kinematics of `observation.state`, the open gripper placed at
`observation.target`, and obstacle points sampled from `observation.scene.*` (in training, a
`camera_cloud_share` of them as a randomised depth camera would see the scene) or taken from
`observation.environment_state`. Each point carries a learned class embedding (robot 0, obstacle 1, target 2)
plus, for robot points, a learned per-point vector. The network predicts a normalised joint step Δq; the
policy returns the next absolute configuration `unnormalize(clamp(q_n + Δq, -1, 1))`.

Training loss (appendix C, FACTS §4): task-space behaviour cloning on the 1,024 loss points of the predicted
and the expert next configuration (mean squared L2 + mean L1), plus `collision_loss_weight` × the mean hinge
`max(0, collision_margin − sdf)` of the predicted loss points against the scene primitives.
"""

from __future__ import annotations

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn

from lerobot_avoid_everything._validation import check_tensor
from lerobot_avoid_everything.contract import OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
from lerobot_avoid_everything.geometry.camera import DEPTH_CLOUD_POINTS, random_camera_views
from lerobot_avoid_everything.geometry.sampling import sample_scene_surface
from lerobot_avoid_everything.geometry.sdf import scene_sdf
from lerobot_avoid_everything.geometry.transforms import pose_to_matrix
from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
from lerobot_avoid_everything.policy.network import MPiFormer, inference_copy
from lerobot_avoid_everything.policy.point_ops import farthest_point_sample, gather_points
from lerobot_avoid_everything.robot.constants import (
    EEF_FRAME,
    GEOMETRY_LINKS,
    JOINT_LIMITS_LOWER,
    JOINT_LIMITS_UPPER,
    clamp_to_limits,
    normalize_joints,
    unnormalize_joints,
)
from lerobot_avoid_everything.robot.kinematics import forward_kinematics
from lerobot_avoid_everything.robot.points import gripper_points, points_at_link_poses

ROBOT, OBSTACLE, TARGET = 0, 1, 2
# One forward kinematics per configuration gives the points' link poses and the gripper's pose (the last).
FK_FRAMES = (*GEOMETRY_LINKS, EEF_FRAME)


def check_dataset_finite(meta) -> None:
    """`ValueError` naming key, episode and frame when the dataset behind `meta` (a LeRobotDatasetMetadata)
    holds a non-finite value in any frame, or in its statistics. The frames are read, not only the statistics: a
    NaN frame need not show in them (LeRobot's mean of a column can be finite where a frame is not, and stats are
    often computed on a sample)."""
    import numpy as np

    from lerobot_avoid_everything.data.frames import check_all_finite

    check_all_finite(meta.root)
    bad = sorted(
        key
        for key, stats in (meta.stats or {}).items()
        for name in ("min", "max", "mean")
        if name in stats and not np.isfinite(np.asarray(stats[name], dtype=np.float64)).all()
    )
    if bad:
        raise ValueError(f"dataset {meta.root}: the statistics of {bad} are not finite")


def rigid_inverse(T: Tensor) -> Tensor:
    """Inverse of rigid transforms `(B, 4, 4)`: `[R t] -> [Rᵀ -Rᵀt]`."""
    R_t = T[:, :3, :3].transpose(1, 2)
    out = torch.zeros_like(T)
    out[:, :3, :3] = R_t
    out[:, :3, 3] = -(R_t @ T[:, :3, 3:])[..., 0]
    out[:, 3, 3] = 1.0
    return out


def _check_key(batch: dict, key: str, shape_tail: tuple) -> Tensor:
    """`batch[key]` with shape `(B, *shape_tail)`; the error names the key that is missing or wrong."""
    if key not in batch:
        raise KeyError(f"batch is missing `{key}` (has {sorted(k for k in batch if isinstance(k, str))})")
    return check_tensor(key, batch[key], (None, *shape_tail))


WORKSPACE_RADIUS_M = 5.0  # no target, obstacle or cloud point of a Panda's task lies this far from its base
MAX_OBSTACLE_SIZE_M = 10.0  # no obstacle size (cuboid side, cylinder radius or height) of a scene is larger
# How far a joint value may lie past a limit: encoder noise, float32 rounding, the rollouts' clamping. Further is a
# state of another robot, or in degrees.
JOINT_TOLERANCE_RAD = 0.05


def _check_batch(batch: dict) -> None:
    """Refuse a meaningless batch with the key named: a tensor that is not floating-point, differing batch sizes,
    no row at all, a target quaternion of zero norm, an empty obstacle cloud, or positions further than
    `WORKSPACE_RADIUS_M` from the base."""
    keys = (OBS_STATE, OBS_TARGET, OBS_GOAL, ACTION, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_ENV_STATE)
    tensors = {k: batch[k] for k in keys if isinstance(batch.get(k), Tensor) and batch[k].ndim > 0}
    for key, t in tensors.items():  # before any range check: a bool or complex tensor has no range to check
        if not t.is_floating_point():
            raise ValueError(f"`{key}` must be a floating-point tensor (float32 or float64), got dtype {t.dtype}")
    sizes = {k: v.shape[0] for k, v in tensors.items()}
    if len(set(sizes.values())) > 1:
        raise ValueError(f"the batch's keys hold different batch sizes: {sizes}")
    empty = [k for k, n in sizes.items() if n == 0]
    if empty:
        raise ValueError(f"`{empty[0]}` holds 0 rows: a batch needs at least one sample")
    target = tensors.get(OBS_TARGET)
    if target is not None and target.shape[-1] == 7:
        zero = target[..., 3:].norm(dim=-1) < 1e-6
        if bool(zero.any()):
            rows = zero.nonzero()[:, 0].tolist()
            raise ValueError(f"`{OBS_TARGET}` has a quaternion of zero norm (no orientation) at rows {rows[:8]}")
    cloud = tensors.get(OBS_ENV_STATE)
    if cloud is not None and cloud.ndim == 3 and cloud.shape[1] == 0:
        raise ValueError(f"`{OBS_ENV_STATE}` is an empty obstacle cloud: a camera saw nothing")
    for key in (OBS_TARGET, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_ENV_STATE):
        if key in tensors and tensors[key].shape[-1] >= 3:
            _check_radius(key, tensors[key][..., :3])
    _check_ranges(tensors)
    _check_sizes(tensors)


def _check_ranges(tensors: dict[str, Tensor]) -> None:
    """Joint values (state, goal, action) within `JOINT_TOLERANCE_RAD` of the joint limits."""
    for key in (OBS_STATE, OBS_GOAL, ACTION):
        q = tensors.get(key)
        if q is None or q.shape[-1] != 7:
            continue
        q = q.detach()
        lower = torch.as_tensor(JOINT_LIMITS_LOWER, device=q.device, dtype=q.dtype) - JOINT_TOLERANCE_RAD
        upper = torch.as_tensor(JOINT_LIMITS_UPPER, device=q.device, dtype=q.dtype) + JOINT_TOLERANCE_RAD
        outside = (q < lower) | (q > upper)
        if bool(outside.any()):
            row, joint = (int(i) for i in outside.nonzero()[0][[0, -1]])
            raise ValueError(
                f"`{key}` row {row} joint {joint + 1} = {float(q.reshape(-1, 7)[row, joint]):.4g} rad is more than"
                f" {JOINT_TOLERANCE_RAD} rad outside its limits [{float(lower[joint] + JOINT_TOLERANCE_RAD):.4f},"
                f" {float(upper[joint] - JOINT_TOLERANCE_RAD):.4f}] (radians of a Franka Panda?)"
            )


def _check_sizes(tensors: dict[str, Tensor]) -> None:
    """Obstacle sizes (cuboid sides, cylinder radius and height) in [0, `MAX_OBSTACLE_SIZE_M`]."""
    for key, columns in ((OBS_SCENE_CUBOIDS, slice(7, 10)), (OBS_SCENE_CYLINDERS, slice(7, 9))):
        rows = tensors.get(key)
        if rows is None or rows.shape[-1] < columns.stop or rows.numel() == 0:
            continue
        sizes = rows[..., columns].detach().float()
        if bool((sizes < 0).any()) or bool((sizes > MAX_OBSTACLE_SIZE_M).any()):
            worst = float(sizes.min()) if bool((sizes < 0).any()) else float(sizes.max())
            raise ValueError(
                f"`{key}` holds an obstacle size of {worst:.4g} m: sizes must be in [0, {MAX_OBSTACLE_SIZE_M}] m"
            )


def _check_radius(key: str, xyz: Tensor) -> None:
    far = xyz.detach().float().norm(dim=-1).amax() if xyz.numel() else None
    if far is not None and bool(far > WORKSPACE_RADIUS_M):
        raise ValueError(
            f"`{key}` holds a position {float(far):.3g} m from the robot base (more than {WORKSPACE_RADIUS_M} m):"
            " not in the base frame, or not in metres?"
        )


class AvoidEverythingPolicy(PreTrainedPolicy):
    config_class = AvoidEverythingConfig
    name = "avoid_everything"

    def generate_model_card(self, dataset_repo_id, model_type, license, tags, cfg=None, dataset_meta=None):
        """The project's card (`hub_cards/model_card.md`), used by LeRobot's `push_model_to_hub`."""
        from lerobot_avoid_everything.policy.card import render_model_card

        return render_model_card(self, cfg, dataset_meta, license=license, tags=tags)

    def __init__(self, config: AvoidEverythingConfig, **kwargs):
        # LeRobot passes dataset_stats / dataset_meta; joint normalisation uses the fixed limits instead.
        super().__init__(config)
        config.validate_features()
        meta = kwargs.get("dataset_meta") or getattr(config, "_runtime_dataset_meta", None)
        if meta is not None:  # training: a dataset with a NaN is refused now, not when a bad frame is drawn
            check_dataset_finite(meta)
        self.config = config
        self.model = MPiFormer(config)
        f = config.point_feature_dim
        self.class_embedding = nn.Embedding(3, f)
        self.robot_point_embedding = nn.Parameter(torch.randn(config.num_robot_points, f) * 0.02)
        robot_idx = torch.linspace(0, 2047, config.num_robot_points).round().long()
        target_idx = torch.linspace(0, 127, config.num_target_points).round().long()
        self.register_buffer("robot_point_index", robot_idx, persistent=False)
        self.register_buffer("target_point_index", target_idx, persistent=False)
        self.reset()

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self) -> None:
        """Nothing to reset: the policy is reactive (one step per call, no action queue)."""
        self.guard_results = None

    # -- point cloud assembly --------------------------------------------------------------------------------
    def _obstacle_points(self, batch: dict[str, Tensor], B: int, dtype: torch.dtype) -> Tensor:
        n = self.config.num_obstacle_points
        if OBS_ENV_STATE in batch:
            cloud = _check_key(batch, OBS_ENV_STATE, (None, 3)).to(dtype)
            if cloud.shape[1] == n:
                return cloud
            if cloud.shape[1] > n:  # downsample: FPS keeps the cloud's coverage
                idx = farthest_point_sample(cloud, n, random_start=self.training).to(cloud.device)
            else:  # too few points: repeat some (max-pooling makes duplicates harmless)
                idx = torch.randint(0, cloud.shape[1], (B, n), device=cloud.device)
                idx[:, : cloud.shape[1]] = torch.arange(cloud.shape[1], device=cloud.device)
            return gather_points(cloud, idx)
        cub = _check_key(batch, OBS_SCENE_CUBOIDS, (None, 10)).to(dtype)
        cyl = _check_key(batch, OBS_SCENE_CYLINDERS, (None, 9)).to(dtype)
        generator = None
        if self.config.deterministic:
            generator = torch.Generator(device=cub.device).manual_seed(self.config.obstacle_sampling_seed)
        points = sample_scene_surface(cub, cyl, n, generator, batch_invariant=generator is not None)
        if self.training and self.config.camera_cloud_share > 0:
            points = self._camera_views(points, cub, cyl, generator)
        return points

    def _camera_views(self, points: Tensor, cub: Tensor, cyl: Tensor, generator: torch.Generator | None) -> Tensor:
        """`points` with a `camera_cloud_share` of the rows replaced by a randomised camera's view of their scene.

        As a depth cloud (`DEPTH_CLOUD_POINTS`) comes in: taken as it is when the network reads as many points, else
        farthest-point downsampled (`_obstacle_points`). A view of twice the points stands in for the camera's
        4,096 there, downsampled the same way: the spacing it leaves is the camera's, at a fraction of the cost."""
        B, n = points.shape[:2]
        u = torch.rand(B, generator=generator, device=points.device)
        rows = torch.nonzero(u < self.config.camera_cloud_share)[:, 0]
        if rows.numel() == 0:
            return points
        downsample = n < DEPTH_CLOUD_POINTS
        views = random_camera_views(cub[rows], cyl[rows], 2 * n if downsample else n, generator)
        if downsample:
            views = gather_points(views, farthest_point_sample(views, n).to(views.device))  # as at inference
        return points.index_copy(0, rows, views)

    def _point_cloud(
        self, T_base_links: Tensor, T_base_target: Tensor, batch: dict[str, Tensor]
    ) -> tuple[Tensor, Tensor]:
        B = T_base_links.shape[0]
        robot = points_at_link_poses(T_base_links, "robot", self.robot_point_index)
        tgt = gripper_points(T_base_target).index_select(1, self.target_point_index)
        obstacles = self._obstacle_points(batch, B, T_base_links.dtype)
        xyz = torch.cat([robot, obstacles, tgt], dim=1)
        emb = self.class_embedding.weight
        feats = torch.cat(
            [
                (emb[ROBOT] + self.robot_point_embedding).expand(B, -1, -1),
                emb[OBSTACLE].expand(B, obstacles.shape[1], -1),
                emb[TARGET].expand(B, tgt.shape[1], -1),
            ],
            dim=1,
        )
        return xyz, feats

    def _next_configuration(self, q: Tensor, batch: dict[str, Tensor]) -> Tensor:
        T_base_target = pose_to_matrix(_check_key(batch, OBS_TARGET, (7,)).to(q.dtype))
        T_base_frames = forward_kinematics(q, FK_FRAMES)
        xyz, feats = self._point_cloud(T_base_frames[:, :-1], T_base_target, batch)
        T_gripper_target = rigid_inverse(T_base_frames[:, -1]) @ T_base_target
        q_n = normalize_joints(q)
        goal_n = None
        if self.config.goal_token:
            goal_n = normalize_joints(_check_key(batch, OBS_GOAL, (7,)).to(q.dtype))
        low_precision = not self.training and self.config.inference_precision == "bfloat16"
        model = self.model if self.training or torch.is_grad_enabled() else self._inference_model()
        with torch.autocast(q.device.type, dtype=torch.bfloat16, enabled=low_precision):
            random_start = not self.config.deterministic and self.training
            delta = model(xyz, feats, q_n, T_base_target, T_gripper_target, goal_n, random_start=random_start)
        delta = delta.to(q.dtype)
        return unnormalize_joints((q_n + delta).clamp(-1.0, 1.0))

    def _inference_model(self) -> MPiFormer:
        """`network.inference_copy` of the model, rebuilt whenever a parameter or buffer changed (an optimiser
        step, `load_state_dict`, `.to()`): kept out of the module tree, so never saved or trained."""
        tensors = (*self.model.parameters(), *self.model.buffers())
        key = (self.config.inference_precision, *((t.data_ptr(), t._version) for t in tensors))
        cached = self.__dict__.get("_inference")
        if cached is None or cached[0] != key:
            dtype = torch.bfloat16 if self.config.inference_precision == "bfloat16" else torch.float32
            cached = self.__dict__["_inference"] = (key, inference_copy(self.model, dtype))
        return cached[1]

    # -- LeRobot interface -----------------------------------------------------------------------------------
    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """`(B, 1, 7)`: the next absolute joint configuration (a chunk of one step)."""
        _check_batch(batch)
        q = _check_key(batch, OBS_STATE, (7,)).float()
        return self._next_configuration(q, batch)[:, None]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """`(B, 7)`: the next absolute joint configuration, rad; through the run-time guard when `config.guard`
        (each row's verdict in `self.guard_results`, a list of `collision.guard.GuardResult`)."""
        self.eval()
        action = self.predict_action_chunk(batch)[:, 0]
        if not self.config.guard:
            self.guard_results = None
            return action
        return self._guard(batch, action)

    def _guard(self, batch: dict[str, Tensor], action: Tensor) -> Tensor:
        """The guard of every row against the obstacles the network read: the cloud when the batch has one,
        else the scene's primitives."""
        import numpy as np

        from lerobot_avoid_everything.collision.guard import guard, observed_obstacles

        q = batch[OBS_STATE].detach().cpu().double().numpy()
        a = action.detach().cpu().double().numpy()
        if OBS_ENV_STATE in batch:
            clouds = batch[OBS_ENV_STATE].detach().cpu().double().numpy()
            obstacles = [observed_obstacles(cloud=c, margin=self.config.guard_cloud_margin) for c in clouds]
        else:
            cub = batch[OBS_SCENE_CUBOIDS].detach().cpu().double().numpy()
            cyl = batch[OBS_SCENE_CYLINDERS].detach().cpu().double().numpy()
            margin = self.config.guard_scene_margin
            obstacles = [observed_obstacles(c, y, margin=margin) for c, y in zip(cub, cyl, strict=True)]
        self.guard_results = [guard(*row) for row in zip(q, a, obstacles, strict=True)]
        out = np.stack([r.q for r in self.guard_results])
        return torch.as_tensor(out, dtype=action.dtype, device=action.device)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        _check_batch(batch)
        q = _check_key(batch, OBS_STATE, (7,)).float()
        q_next = _check_key(batch, ACTION, (7,)).float()
        if self.training and self.config.input_noise_std > 0:
            q = clamp_to_limits(q + torch.randn_like(q) * self.config.input_noise_std)
        q_pred = self._next_configuration(q, batch)
        T_pred = forward_kinematics(q_pred, FK_FRAMES)
        pred_pts = points_at_link_poses(T_pred[:, :-1], "loss")
        with torch.no_grad():
            T_next = forward_kinematics(q_next, FK_FRAMES)
            expert_pts = points_at_link_poses(T_next[:, :-1], "loss")
        diff = pred_pts - expert_pts
        bc = diff.square().sum(-1).mean() + diff.abs().sum(-1).mean()
        if OBS_SCENE_CUBOIDS in batch and OBS_SCENE_CYLINDERS in batch:
            sdf = scene_sdf(pred_pts, batch[OBS_SCENE_CUBOIDS].float(), batch[OBS_SCENE_CYLINDERS].float())
            collision = torch.relu(self.config.collision_margin - sdf).mean()
        else:  # a point-cloud-only batch has no signed distance to learn from
            collision = torch.zeros((), device=q.device)
        loss = bc + self.config.collision_loss_weight * collision
        with torch.no_grad():
            err = (T_pred[:, -1, :3, 3] - T_next[:, -1, :3, 3]).norm(dim=-1)
        info = {"bc": bc.item(), "collision": collision.item(), "position_error_cm": err.mean().item() * 100}
        return loss, info
