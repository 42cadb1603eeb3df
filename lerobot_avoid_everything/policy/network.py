"""The Mπformer network (appendix A; shared/reference/FACTS.md §2–3): PointNet++ encoder, transformer, Δq head.

Inputs are the assembled point cloud `(B, P, 3)` with per-point features `(B, P, F)` and the normalised joints
`(B, 7)`; the output is the normalised joint step Δq `(B, 7)`. Assembling the cloud from the data contract is
the policy's job (`modeling_avoid_everything.py`).
"""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING

import torch
import torch.utils.checkpoint
from torch import nn

from lerobot_avoid_everything.policy.point_ops import ball_query, farthest_point_sample, gather_points

if TYPE_CHECKING:
    from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig

# Workspace box for the positional encoding of point-token centres (FACTS §3).
WORKSPACE_LOW = (-1.5, -1.5, -0.1)
WORKSPACE_HIGH = (1.5, 1.5, 1.5)


class SetAbstraction(nn.Module):
    """FPS keeps `ratio` of the points; each centre's ball of ≤ K neighbours goes through a shared MLP
    (neighbour feature ⊕ offset from the centre), then max-pool. BatchNorm + ReLU between layers, plain last.

    Offsets are divided by the ball's radius (so they span [-1, 1], as PointNet++'s `normalize_xyz`): raw
    offsets of a 5 cm ball are ~50x smaller than the unit-scale point features beside them, and the first layer
    then sees almost no geometry.

    The first layer is linear in (feature ⊕ offset): `W [f_n, (p_n − c) / r] = W [f_n, p_n / r] − W_xyz c / r`,
    so it runs once per point and once per centre, and only its output is gathered per (centre, neighbour): the
    grouped input and its GEMM over `B·M·K` rows (16–64x the points) are never formed. It runs in fp32 even under
    bf16 autocast (`p_n / r` reaches ~30 and the difference must keep millimetres). The later layers run
    channels-last as `Linear` on the flattened `(B·M·K, C)` neighbours: one GEMM per layer, which the CPU's BLAS
    (and bf16 AMX under autocast) runs faster than 1x1 convolutions on `(B, C, M, K)`.
    With `checkpoint`, the per-neighbour activations (most of the training memory) are recomputed in the
    backward pass instead of being kept; BatchNorm's running statistics then see each batch twice, which only
    doubles their effective momentum.
    """

    def __init__(
        self,
        ratio: float,
        radius: float,
        max_neighbors: int,
        in_features: int,
        widths: tuple[int, ...],
        checkpoint: bool = False,
    ):
        super().__init__()
        self.ratio, self.radius, self.max_neighbors, self.checkpoint = ratio, radius, max_neighbors, checkpoint
        layers: list[nn.Module] = []
        width = in_features + 3
        for i, w in enumerate(widths):
            layers.append(nn.Linear(width, w, bias=i == len(widths) - 1))
            if i < len(widths) - 1:
                layers += [nn.BatchNorm1d(w), nn.ReLU(inplace=True)]
            width = w
        self.mlp = nn.Sequential(*layers)

    def _first_layer(
        self, xyz: torch.Tensor, features: torch.Tensor, centres: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """`(per point (B, N, w), per centre (B, M, w))`: the first layer is their difference at each pair."""
        first = self.mlp[0]
        with torch.autocast(xyz.device.type, enabled=False):
            w = first.weight.float()
            bias = None if first.bias is None else first.bias.float()
            per_point = nn.functional.linear(torch.cat([features.float(), xyz.float() / self.radius], -1), w, bias)
            per_centre = nn.functional.linear(centres.float() / self.radius, w[:, features.shape[-1] :])
        return per_point, per_centre

    def _pool(self, per_point: torch.Tensor, nbr: torch.Tensor, per_centre: torch.Tensor) -> torch.Tensor:
        B, M, K = nbr.shape
        N, w = per_point.shape[1:]
        # A ball with fewer than K points is padded with its first neighbour, and the padding rows are exact
        # copies of it (same point, same centre): 89 % of SA1's rows on the paper's clouds, 16 % and 31 % of
        # SA2's and SA3's. The layers run once per distinct (centre, neighbour) and each ball's max is taken
        # over its distinct rows. BatchNorm's batch statistics count each row as often as it appears, so the
        # function and its gradient are those of the MLP over all B·M·K rows, max-pooled.
        distinct = torch.ones_like(nbr, dtype=torch.bool)
        distinct[..., 1:] = nbr[..., 1:] != nbr[..., :1]  # the neighbours of a ball are distinct, ascending
        keep = distinct.reshape(-1).nonzero().squeeze(1)
        ball = keep // K  # (R,) the ball (b·M + m) of each distinct row
        point_rows = (nbr + N * torch.arange(B, device=nbr.device)[:, None, None]).reshape(-1)[keep]
        x = per_point.reshape(B * N, w).index_select(0, point_rows) - per_centre.reshape(B * M, w).index_select(0, ball)
        counts = None
        for layer in self.mlp[1:]:
            if isinstance(layer, nn.BatchNorm1d) and layer.training:
                if counts is None:  # a ball's first row also stands for its K − found padding copies
                    found = distinct.sum(-1).reshape(-1)
                    counts = torch.ones(keep.numel(), dtype=x.dtype, device=x.device)
                    counts.index_add_(0, found.cumsum(0) - found, (K - found).to(x.dtype))
                x = _counted_batch_norm(x, counts, layer)
            else:
                x = layer(x)
        return _BallMax.apply(x, ball, B * M).reshape(B, M, -1)

    def forward(
        self, xyz: torch.Tensor, features: torch.Tensor, random_start: bool
    ) -> tuple[torch.Tensor, torch.Tensor]:
        num_centres = max(1, int(round(xyz.shape[1] * self.ratio)))
        centre_idx = farthest_point_sample(xyz, num_centres, random_start).to(xyz.device)
        centres = gather_points(xyz, centre_idx)  # (B, M, 3)
        nbr = ball_query(xyz, centres, self.radius, self.max_neighbors)  # (B, M, K)
        per_point, per_centre = self._first_layer(xyz, features, centres)
        if self.checkpoint and torch.is_grad_enabled():
            pooled = torch.utils.checkpoint.checkpoint(self._pool, per_point, nbr, per_centre, use_reentrant=False)
            return centres, pooled
        return centres, self._pool(per_point, nbr, per_centre)  # (B, M, C)


class _BallMax(torch.autograd.Function):
    """Max over the rows of each ball: `x (R, C)`, `ball (R,)` in [0, n) -> `(n, C)`, every ball non-empty. The
    backward passes each ball's gradient to the row holding its max (to each, for exact ties), keeping only a
    boolean mask: neither the rows themselves nor a padded `(n, K, C)` layout of them."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, ball: torch.Tensor, n: int) -> torch.Tensor:
        index = ball[:, None].expand_as(x)
        out = x.new_empty(n, x.shape[1]).scatter_reduce_(0, index, x, "amax", include_self=False)
        if ctx.needs_input_grad[0]:
            ctx.save_for_backward(ball, x == out.index_select(0, ball))
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        ball, is_max = ctx.saved_tensors
        return grad.index_select(0, ball).mul_(is_max), None, None


def _sync_group():
    """The process group the batch statistics are all-reduced over: the default one when several processes
    train together (torchrun, `accelerate launch`: DDP), else None. As `nn.SyncBatchNorm`, every rank must then
    run the same training forward and backward."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        return dist.group.WORLD
    return None


def _all_sum(t: torch.Tensor, group) -> torch.Tensor:
    if group is not None:
        import torch.distributed as dist

        dist.all_reduce(t, op=dist.ReduceOp.SUM, group=group)
    return t


def _counted_batch_norm(x: torch.Tensor, counts: torch.Tensor, bn: nn.BatchNorm1d) -> torch.Tensor:
    """Training-mode `bn` (affine, with running statistics and a momentum, as `SetAbstraction` builds it) over
    the rows of `x (R, C)` with row r counted `counts[r]` times: the output, gradient and running statistics of
    `bn` over the rows repeated (`F.batch_norm`'s biased variance for normalising, the unbiased one for the
    running average). Under several processes the statistics are those of the global batch (the counts, sums
    and squared deviations of every rank all-reduced), so N processes of batch B/N train as one of batch B."""
    group = _sync_group()
    with torch.no_grad():
        sums = _all_sum(torch.cat([counts.sum()[None], counts @ x]), group)
        n, mean = sums[0], sums[1:] / sums[0]
        var = _all_sum(counts @ (x - mean).square(), group) / n
        bn.num_batches_tracked.add_(1)
        bn.running_mean.lerp_(mean.to(bn.running_mean.dtype), bn.momentum)
        bn.running_var.lerp_((var * n / (n - 1)).to(bn.running_var.dtype), bn.momentum)
    return _CountedBatchNorm.apply(x, counts, n, mean, torch.rsqrt(var + bn.eps), bn.weight, bn.bias, group)


class _CountedBatchNorm(torch.autograd.Function):
    """`(x − mean) · invstd · weight + bias` with `mean` and `invstd` the counted batch statistics of `x` (over
    `n` counted rows, all ranks'), and the gradient through them. Keeps only the normalised rows for the backward
    pass (autograd through the expression would keep the centred rows and their squares too: the largest tensors
    of a training step)."""

    @staticmethod
    def forward(ctx, x, counts, n, mean, invstd, weight, bias, group):
        x_hat = torch.sub(x, mean).mul_(invstd)
        ctx.save_for_backward(x_hat, counts, n, invstd, weight)
        ctx.group = group
        return torch.addcmul(bias, x_hat, weight)

    @staticmethod
    def backward(ctx, grad):
        x_hat, counts, n, invstd, weight = ctx.saved_tensors
        grad_bias = grad.sum(0)
        grad_weight = (grad * x_hat).sum(0)
        # The input's gradient needs both sums over the global batch (every rank's rows move the statistics);
        # the parameters get this rank's sums, which DDP averages with the others' as for every parameter.
        sum_g, sum_gx = grad_bias, grad_weight
        if ctx.group is not None:
            sum_g, sum_gx = _all_sum(torch.cat([grad_bias, grad_weight]), ctx.group).chunk(2)
        # Row r stands for counts[r] copies; only the one its max-pool picked carries `grad` (the copies are
        # equal): summed over the copies, d/dx_r = w·invstd·(g_r − counts_r (Σg + x̂_r Σg·x̂) / n).
        # In place on one (R, C) buffer: at full size these are the largest tensors of the backward pass.
        grad_x = torch.addcmul(sum_g, x_hat, sum_gx).mul_(counts[:, None] / n).neg_().add_(grad)
        return grad_x.mul_(weight * invstd), None, None, None, None, grad_weight, grad_bias, None


def fold_batchnorm(mlp: nn.Sequential) -> nn.Sequential:
    """The eval-mode `mlp` with each BatchNorm folded into the Linear before it (a new module; one GEMM + ReLU
    per layer, the same outputs up to rounding)."""
    layers = list(mlp)
    for i, bn in enumerate(layers):
        if not isinstance(bn, nn.BatchNorm1d):
            continue
        lin = layers[i - 1]
        scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
        bias = bn.bias - bn.running_mean * scale
        if lin.bias is not None:
            bias = bias + lin.bias * scale
        # skip_init: a default-initialised Linear would draw from the global RNG, which the policy's obstacle
        # sampling also draws from.
        folded = nn.utils.skip_init(nn.Linear, lin.in_features, lin.out_features, device=lin.weight.device)
        folded.weight.data.copy_(lin.weight * scale[:, None])
        folded.bias.data.copy_(bias)
        layers[i - 1], layers[i] = folded, nn.Identity()
    return nn.Sequential(*layers)


@torch.no_grad()
def inference_copy(model: MPiFormer, dtype: torch.dtype = torch.float32) -> MPiFormer:
    """A frozen eval copy of `model` for repeated inference: BatchNorm folded once (`fold_batchnorm`), and with
    `dtype=torch.bfloat16` the weights of every layer that autocast runs in bf16 stored in bf16, so that a call
    does not cast 25 M weights again (LayerNorms and each set abstraction's fp32 first layer stay fp32)."""
    copy_ = copy.deepcopy(model).eval()
    for sa in copy_.sa:
        sa.mlp = fold_batchnorm(sa.mlp)
    if dtype != torch.float32:
        firsts = {id(sa.mlp[0]) for sa in copy_.sa}
        for module in copy_.modules():
            if isinstance(module, nn.Linear) and id(module) not in firsts:
                module.to(dtype)
            elif isinstance(module, nn.MultiheadAttention):
                module.in_proj_weight.data = module.in_proj_weight.data.to(dtype)
                module.in_proj_bias.data = module.in_proj_bias.data.to(dtype)
    return copy_.requires_grad_(False)


def sinusoidal_position_encoding(xyz: torch.Tensor, dim: int, max_octaves: float = 8.0) -> torch.Tensor:
    """Fixed 3-D sinusoidal encoding `(B, M, dim)` of positions normalised over the workspace box to [0, 1].

    Frequencies are log-spaced from π to π·2^max_octaves per unit, so the finest wavelength is about 2 cm over
    the 3 m box (finer ones only add noise at the scale of the SA3 centres).
    """
    low = torch.tensor(WORKSPACE_LOW, device=xyz.device, dtype=xyz.dtype)
    high = torch.tensor(WORKSPACE_HIGH, device=xyz.device, dtype=xyz.dtype)
    u = ((xyz - low) / (high - low)).clamp(0.0, 1.0)
    n_freq = max(1, dim // 6)  # sin and cos per frequency per axis
    freqs = math.pi * torch.logspace(0.0, max_octaves, n_freq, base=2.0, device=xyz.device, dtype=xyz.dtype)
    angles = u[..., None] * freqs  # (B, M, 3, n_freq)
    enc = torch.cat([angles.sin(), angles.cos()], dim=-1).flatten(-2)  # (B, M, 6 n_freq)
    return nn.functional.pad(enc, (0, dim - enc.shape[-1]))


def _pose_features(T: torch.Tensor) -> torch.Tensor:
    """`(B, 4, 4)` -> `(B, 9)`: position and the first two rotation columns (continuous in the rotation)."""
    return torch.cat([T[:, :3, 3], T[:, :3, 0], T[:, :3, 1]], dim=-1)


class MPiFormer(nn.Module):
    """PointNet++ (three set-abstraction layers) → point tokens with a 3-D position encoding, plus a joint token
    (linear map of the normalised joints) and a learned action token → pre-norm transformer encoder → the action
    token's output → one linear layer → Δq (appendix A).

    `forward(xyz (B, P, 3), features (B, P, F), q_normalized (B, 7), T_base_target (B, 4, 4),
    T_gripper_target (B, 4, 4), goal_normalized (B, 7) | None)` returns the normalised step `(B, 7)`.

    One deviation from the appendix, on by default (`cfg.target_token`; off gives the appendix's model): a
    target token, a linear map of the target pose in the base frame and in the current gripper's frame (each
    as position + the first two rotation columns, a continuous encoding), beside the joint token. The target's
    gripper points stay in the cloud. Measured reason (benchmarks/RESULTS.md, "learning"): with only the
    cloud, the target's pose must survive three rounds of farthest-point sampling and max-pooling into a
    handful of tokens, and the CPU preset learns the step's direction several times slower per sample than
    with the token. The gripper-frame pose is zero error at the goal: a policy that must stop within 1 cm reads
    how far it still is without re-deriving the forward kinematics from the joints.

    A second deviation, on by default (`cfg.goal_token`): a goal token, a linear map of the normalised goal
    configuration and of its difference from the current joints. A target pose has many IK solutions (a median
    of 21); the expert ends at one of them, and which one differs from episode to episode, so a network given
    only the pose must learn the inverse kinematics and average over that choice. Given the goal of one rule
    (`task.choose_goal`; the data's expert planned to it), the step's direction in joint space is read off
    the token. Measured reason (benchmarks/RESULTS.md, "goal"): with the goal, a blind MLP control reaches 91 %
    of tabletop problems against 24 % without it.

    Two choices of scale, measured in benchmarks/RESULTS.md ("Learning"), make it learn as fast per sample as an
    MLP on the joints and target pose; the layers are the appendix's:
    - the token-type embedding starts at std 0.02 (transformer practice), not `nn.Embedding`'s 1: at std 1 it
      is ~10x the joint token's content, so the pre-norm LayerNorms hand the attention and the head an almost
      constant vector and the joint and target signal must be amplified out of it over thousands of steps;
    - the head predicts Δq in units of `cfg.delta_scale` (a typical normalised step): a head whose weights must
      be ~1e-3 to output ~0.02 after the final LayerNorm is updated by Adam at ~100 % of its size per step at
      the CPU preset's rate.
    """

    def __init__(self, cfg: AvoidEverythingConfig):
        super().__init__()
        d = self.dim = cfg.dim_model
        self.sa = nn.ModuleList()
        in_features = cfg.point_feature_dim
        for radius, widths in zip(cfg.sa_radii, cfg.sa_widths, strict=True):
            self.sa.append(
                SetAbstraction(
                    cfg.sa_ratio, radius, cfg.sa_max_neighbors, in_features, tuple(widths), cfg.checkpoint_point_encoder
                )
            )
            in_features = widths[-1]
        self.point_proj = nn.Linear(in_features, d) if in_features != d else nn.Identity()
        self.joint_token = nn.Linear(7, d)
        self.target_token = nn.Linear(18, d) if cfg.target_token else None
        self.goal_token = nn.Linear(14, d) if cfg.goal_token else None
        self.action_token = nn.Parameter(torch.zeros(1, 1, d))
        # point tokens, joint token, action token, target token (and goal token): a model without the goal token
        # keeps the state dict it had before there was one.
        self.token_type = nn.Embedding(5 if cfg.goal_token else 4, d)
        layer = nn.TransformerEncoderLayer(
            d, cfg.n_heads, cfg.dim_feedforward, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.transformer = nn.TransformerEncoder(layer, cfg.n_layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        self.head = nn.Linear(d, 7)
        self.delta_scale = cfg.delta_scale
        nn.init.normal_(self.action_token, std=0.02)
        nn.init.normal_(self.token_type.weight, std=0.02)
        # Start from small steps (a fraction of `delta_scale`): a default-initialised head asks for steps of
        # several `delta_scale`, which the clamp to the joint limits can saturate.
        nn.init.normal_(self.head.weight, std=0.02)
        nn.init.zeros_(self.head.bias)

    def forward(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor,
        q_normalized: torch.Tensor,
        T_base_target: torch.Tensor,
        T_gripper_target: torch.Tensor,
        goal_normalized: torch.Tensor | None = None,
        random_start: bool = False,
    ) -> torch.Tensor:
        for sa in self.sa:
            xyz, features = sa(xyz, features, random_start)
        tokens = self.point_proj(features) + sinusoidal_position_encoding(xyz, self.dim)
        B = tokens.shape[0]
        types = self.token_type.weight
        seq = [tokens + types[0], self.joint_token(q_normalized)[:, None] + types[1]]
        if self.target_token is not None:
            pose = torch.cat([_pose_features(T_base_target), _pose_features(T_gripper_target)], dim=-1)
            seq.append(self.target_token(pose)[:, None] + types[3])
        if self.goal_token is not None:
            if goal_normalized is None:
                raise ValueError("this model has a goal token: pass the normalised goal configuration")
            goal = torch.cat([goal_normalized, goal_normalized - q_normalized], dim=-1)
            seq.append(self.goal_token(goal)[:, None] + types[4])
        seq = torch.cat([*seq, self.action_token.expand(B, -1, -1) + types[2]], dim=1)  # action token last
        *layers, last = self.transformer.layers
        for layer in layers:
            seq = layer(seq)
        out = self.transformer.norm(_action_token_layer(last, seq))
        return self.head(out) * self.delta_scale


def _action_token_layer(layer: nn.TransformerEncoderLayer, seq: torch.Tensor) -> torch.Tensor:
    """The pre-norm encoder `layer` applied to `seq (B, N, d)`, returning only the last (action) token's output
    `(B, d)`: the head reads nothing else, so the last layer's queries, attention output and feed-forward
    network are needed for that one row (every token is still a key and value). This is the same function as
    the full layer's row -1 (dropout aside, which now draws for one row); at full size it skips ~5 % of a
    step's FLOPs (benchmarks/RESULTS.md, "Policy")."""
    h = layer.norm1(seq)
    attn = layer.self_attn(h[:, -1:], h, h, need_weights=False)[0]
    x = seq[:, -1] + layer.dropout1(attn[:, 0])
    ff = layer.linear2(layer.dropout(layer.activation(layer.linear1(layer.norm2(x)))))
    return x + layer.dropout2(ff)
