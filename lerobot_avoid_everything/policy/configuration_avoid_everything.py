"""Configuration of the Avoid Everything policy (the Mπformer), registered with LeRobot as `avoid_everything`.

Defaults are the paper's (Fishman et al., "Avoid Everything", CoRL 2024, appendix A/C/E; shared/reference/
FACTS.md §2–4). The `configs/` presets scale the network down for CPU work.

Input/output contract (keys from the data contract of shared/DESIGN.md):
- `observation.state (B, 7)`: joint angles, rad.
- `observation.target (B, 7)`: target `right_gripper` pose, xyz + quaternion wxyz, base frame.
- `observation.goal (B, 7)` (with `goal_token`, the default): the goal configuration, rad, the one IK solution
  of the target that `task.choose_goal` chose for the problem (datasets carry it, by the rule their
  `goal_rule` names; the env, the evaluation and the reach loop compute it once per target by the default rule,
  ROPE/DAgger keep each dataset episode's).
- obstacles, either `observation.scene.cuboids (B, K, 10)` + `observation.scene.cylinders (B, M, 9)` (fully
  observed; the policy samples the surface) or `observation.environment_state (B, N, 3)` (a point cloud).
- `action (B, 7)`: the next absolute joint configuration, rad (training target, and `select_action`'s output:
  the network's, passed through the run-time guard when `guard` is on; `predict_action_chunk` is the network's).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig
from lerobot.optim.schedulers import LRSchedulerConfig
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

from lerobot_avoid_everything.contract import OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
from lerobot_avoid_everything.policy.schedulers import LinearWarmupConstantSchedulerConfig


@PreTrainedConfig.register_subclass("avoid_everything")
@dataclass
class AvoidEverythingConfig(PreTrainedConfig):
    # -- point cloud input (FACTS §2)
    num_robot_points: int = 2048  # taken evenly from the fixed 2,048-point sample
    num_obstacle_points: int = 4096
    num_target_points: int = 128
    point_feature_dim: int = 4  # learned class embedding (+ per-robot-point embedding)
    # Share of training samples (drawn per sample) whose obstacle cloud is what the env's randomised depth
    # camera would see of the scene's primitives (`geometry.camera.sample_camera_view`: rays through random
    # pixels, each stopped at the first primitive it meets) instead of their whole surface. The paper trains on whole surfaces
    # (0.0); a camera shows about a fifth of a cubby, and a network that has only seen whole scenes has no prior
    # for what a partial cloud hides. The collision loss still reads the whole scene. Inference never changes.
    camera_cloud_share: float = 0.0

    # -- PointNet++ encoder (FACTS §3)
    sa_ratio: float = 0.25
    sa_radii: tuple[float, ...] = (0.05, 0.30, 0.50)
    sa_max_neighbors: int = 64
    sa_widths: tuple[tuple[int, ...], ...] = ((64, 64, 64), (128, 128, 256), (256, 512, 512))
    # Recompute the per-neighbour activations in the backward pass (benchmarks/RESULTS.md: ~1.5x less training
    # memory per sample at full size, ~1.2x the time).
    checkpoint_point_encoder: bool = False

    # -- transformer
    dim_model: int = 512
    n_heads: int = 8
    n_layers: int = 8
    dim_feedforward: int = 2048
    dropout: float = 0.1
    # A target-pose token beside the joint token: the first deviation from the appendix (see `MPiFormer`'s
    # docstring and benchmarks/RESULTS.md, "Learning"). False for both tokens gives the appendix's model.
    target_token: bool = True
    # A goal-configuration token beside them: the second deviation, on by default. A target pose has many IK
    # solutions and an expert free to choose among them ends at different ones from episode to episode; given
    # the one goal of a rule the policy can repeat (`task.choose_goal`; the data's expert plans to it), the
    # step's direction in joint space is read off the token (benchmarks/RESULTS.md, "learning_goal": the MLP
    # control and the Mπformer with and without it, per problem type). Needs `observation.goal`.
    goal_token: bool = True
    # The head outputs Δq (normalised joints) in units of this step; 0.05 is about the largest normalised step
    # of the expert at the velocity limits and 18 fps (2 · 2.175 / 18 / 5.79 = 0.042 for joint 1).
    delta_scale: float = 0.05

    # -- losses and training (FACTS §4)
    collision_loss_weight: float = 5.0
    collision_margin: float = 0.03  # m, hinge max(0, margin - sdf)
    input_noise_std: float = 0.015  # rad, on the input configuration, training only
    deterministic: bool = False  # fixed FPS start and fixed obstacle samples at inference (evaluation)
    obstacle_sampling_seed: int = 0  # used when `deterministic`
    # "bfloat16" runs the network under autocast at inference (AMX/tensor cores); training stays float32.
    inference_precision: str = "float32"

    # -- run-time guard (`collision.guard`)
    # `select_action` moves each command out of the obstacles the batch shows (the scene's primitives, or the
    # obstacle cloud), off self-collision and through no obstacle on the way, or holds the current configuration;
    # a clear command passes unchanged. It reads only the observation the network reads. `predict_action_chunk`
    # is the network alone: ROPE and DAgger learn from its collisions, and the evaluation's `policy` method
    # reports it (`policy_guarded` beside it).
    guard: bool = True
    # Clearance (m) it keeps from the scene's primitives (exact: under the goal rule's 5 mm, so goals stay
    # reachable) and from a cloud's points (they sample the surfaces ~1-2 cm apart; 1 cm also rules out a
    # collision with seen geometry). A real camera's cloud loses the points within its robot filter's margin of
    # the arm: the reach loop raises the cloud margin above that (`real.reach`).
    guard_scene_margin: float = 0.003
    guard_cloud_margin: float = 0.01

    # -- optimiser and schedule presets (appendix E)
    optimizer_lr: float = 5e-5
    optimizer_warmup_start_lr: float = 1e-5
    optimizer_warmup_steps: int = 5000
    optimizer_final_lr: float | None = None  # None: constant after warm-up (the paper); else cosine decay to it
    optimizer_weight_decay: float = 1e-4
    optimizer_betas: tuple[float, float] = (0.9, 0.95)
    optimizer_grad_clip_norm: float = 1.0

    # Joints are normalised by the fixed limits inside the model, never by dataset statistics (LeRobot replaces
    # dataset stats on fine-tuning), so every feature passes the normaliser unchanged.
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.IDENTITY,
            "ENV": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    def __post_init__(self):
        super().__post_init__()
        self._validate_points()
        self._validate_network()
        if self.optimizer_final_lr is not None and not 0.0 < self.optimizer_final_lr <= self.optimizer_lr:
            raise ValueError(
                f"`optimizer_final_lr` must be in (0, optimizer_lr={self.optimizer_lr}], got {self.optimizer_final_lr}"
            )
        for name in ("guard_scene_margin", "guard_cloud_margin"):
            if not 0.0 <= getattr(self, name) <= 0.2:
                raise ValueError(f"`{name}` must be in [0, 0.2] m, got {getattr(self, name)}")
        if self.inference_precision not in ("float32", "bfloat16"):
            raise ValueError(f"`inference_precision` must be 'float32' or 'bfloat16', got {self.inference_precision!r}")

    def _validate_points(self) -> None:
        if not 1 <= self.num_robot_points <= 2048:
            raise ValueError(f"`num_robot_points` must be in [1, 2048], got {self.num_robot_points}")
        for name in ("num_obstacle_points", "num_target_points", "point_feature_dim", "sa_max_neighbors"):
            if getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.camera_cloud_share <= 1.0:
            raise ValueError(f"`camera_cloud_share` must be in [0, 1], got {self.camera_cloud_share}")
        if self.num_target_points > 128:
            raise ValueError(f"`num_target_points` must be <= 128 (the gripper sample), got {self.num_target_points}")
        if not 0.0 < self.sa_ratio <= 1.0:
            raise ValueError(f"`sa_ratio` must be in (0, 1], got {self.sa_ratio}")
        if len(self.sa_radii) != len(self.sa_widths) or not self.sa_radii:
            raise ValueError(
                f"`sa_radii` ({len(self.sa_radii)}) and `sa_widths` ({len(self.sa_widths)}) need one entry per SA layer"
            )

    def _validate_network(self) -> None:
        if self.dim_model % self.n_heads:
            raise ValueError(f"`dim_model` ({self.dim_model}) must be divisible by `n_heads` ({self.n_heads})")
        if self.dim_model < 6:
            raise ValueError(f"`dim_model` must be >= 6 for the 3-D position encoding, got {self.dim_model}")
        if not self.delta_scale > 0.0:
            raise ValueError(f"`delta_scale` must be positive, got {self.delta_scale}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"`dropout` must be in [0, 1), got {self.dropout}")

    # -- LeRobot hooks
    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> LRSchedulerConfig:
        return LinearWarmupConstantSchedulerConfig(
            num_warmup_steps=self.optimizer_warmup_steps,
            start_factor=self.optimizer_warmup_start_lr / self.optimizer_lr,
            final_factor=None if self.optimizer_final_lr is None else self.optimizer_final_lr / self.optimizer_lr,
        )

    def validate_features(self) -> None:
        missing = [k for k in (OBS_STATE, OBS_TARGET) if k not in self.input_features]
        if missing:
            raise ValueError(f"avoid_everything needs input feature(s) {missing}; got {sorted(self.input_features)}")
        if self.goal_token and OBS_GOAL not in self.input_features:
            raise ValueError(
                f"`policy.goal_token=true` needs the input feature `{OBS_GOAL}` (the goal configuration), which this"
                " dataset lacks: it was built before goals were recorded. Rebuild it with"
                " `python -m dataset_builders.generate` (or `dataset_builders.convert_reference`, which derives the"
                " goal from each episode's last configuration), or train without the goal token:"
                " `--policy.goal_token=false`"
            )
        has_scene = OBS_SCENE_CUBOIDS in self.input_features and OBS_SCENE_CYLINDERS in self.input_features
        if not has_scene and OBS_ENV_STATE not in self.input_features:
            raise ValueError(
                f"avoid_everything needs obstacles: `{OBS_SCENE_CUBOIDS}` + `{OBS_SCENE_CYLINDERS}` or `{OBS_ENV_STATE}`"
            )

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
