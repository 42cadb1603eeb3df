"""The Mπformer network (appendix A; shared/reference/FACTS.md §2–3): PointNet++ encoder, transformer, Δq head.

Inputs are the assembled point cloud `(B, P, 3)` with per-point features `(B, P, F)` and the normalised joints
`(B, 7)`; the output is the normalised joint step Δq `(B, 7)`. Assembling the cloud from the data contract is
the policy's job (`modeling_avoid_everything.py`).
"""

from __future__ import annotations

import math

import torch
import torch.utils.checkpoint
from torch import nn

from lerobot_avoid_everything.policy.point_ops import ball_query, farthest_point_sample, gather_points

# Workspace box for the positional encoding of point-token centres (FACTS §3).
WORKSPACE_LOW = (-1.5, -1.5, -0.1)
WORKSPACE_HIGH = (1.5, 1.5, 1.5)


class SetAbstraction(nn.Module):
    """FPS keeps `ratio` of the points; each centre's ball of ≤ K neighbours goes through a shared MLP
    (neighbour feature ⊕ offset from the centre), then max-pool. BatchNorm + ReLU between layers, plain last.

    The MLP runs channels-last as `Linear` on the flattened `(B·M·K, C)` neighbours: one GEMM per layer, which
    the CPU's BLAS (and bf16 AMX under autocast) runs faster than 1x1 convolutions on `(B, C, M, K)`.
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

    def _pool(self, grouped: torch.Tensor) -> torch.Tensor:
        B, M, K, C = grouped.shape
        x = grouped.reshape(B * M * K, C)
        x = self.mlp(x) if self.training else _folded_mlp(self.mlp, x)
        return x.reshape(B, M, K, -1).amax(dim=2)

    def forward(
        self, xyz: torch.Tensor, features: torch.Tensor, random_start: bool
    ) -> tuple[torch.Tensor, torch.Tensor]:
        num_centres = max(1, int(round(xyz.shape[1] * self.ratio)))
        centre_idx = farthest_point_sample(xyz, num_centres, random_start).to(xyz.device)
        centres = gather_points(xyz, centre_idx)  # (B, M, 3)
        nbr = ball_query(xyz, centres, self.radius, self.max_neighbors)  # (B, M, K)
        grouped = torch.cat([gather_points(features, nbr), gather_points(xyz, nbr) - centres[:, :, None]], dim=-1)
        if self.checkpoint and torch.is_grad_enabled():
            return centres, torch.utils.checkpoint.checkpoint(self._pool, grouped, use_reentrant=False)
        return centres, self._pool(grouped)  # (B, M, C)


def _folded_mlp(mlp: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """`mlp(x)` in eval mode with each BatchNorm folded into the Linear before it (one GEMM + ReLU per layer).

    Folding costs a few small matrix products per call and keeps the checkpoint's parameters as trained.
    """
    layers = list(mlp)
    i = 0
    while i < len(layers):
        lin = layers[i]
        if i + 1 < len(layers) and isinstance(layers[i + 1], nn.BatchNorm1d):
            bn = layers[i + 1]
            scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
            bias = bn.bias - bn.running_mean * scale
            x = torch.addmm(bias, x, (lin.weight * scale[:, None]).t()).relu_()
            i += 3  # Linear, BatchNorm, ReLU
        else:
            x = lin(x)
            i += 1
    return x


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


class MPiFormer(nn.Module):
    def __init__(self, cfg):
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
        self.action_token = nn.Parameter(torch.zeros(1, 1, d))
        self.token_type = nn.Embedding(3, d)  # point tokens, joint token, action token
        layer = nn.TransformerEncoderLayer(
            d, cfg.n_heads, cfg.dim_feedforward, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.transformer = nn.TransformerEncoder(layer, cfg.n_layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        self.head = nn.Linear(d, 7)
        nn.init.normal_(self.action_token, std=0.02)
        # Start from small steps: a default-initialised head asks for ±1 rad steps, the clamp to the joint
        # limits then saturates and passes no gradient, and training stalls.
        nn.init.normal_(self.head.weight, std=1e-3)
        nn.init.zeros_(self.head.bias)

    def forward(
        self, xyz: torch.Tensor, features: torch.Tensor, q_normalized: torch.Tensor, random_start: bool = False
    ):
        for sa in self.sa:
            xyz, features = sa(xyz, features, random_start)
        tokens = self.point_proj(features) + sinusoidal_position_encoding(xyz, self.dim)
        B = tokens.shape[0]
        joint = self.joint_token(q_normalized)[:, None]
        action = self.action_token.expand(B, -1, -1)
        types = self.token_type.weight
        seq = torch.cat([tokens + types[0], joint + types[1], action + types[2]], dim=1)
        out = self.transformer(seq)
        return self.head(out[:, -1])
