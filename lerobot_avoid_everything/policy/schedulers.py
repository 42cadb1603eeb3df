"""The paper's learning-rate schedule as a LeRobot scheduler: linear warm-up from a start rate, then constant
(or, for short runs, a cosine decay to a final rate at the last training step)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from lerobot.optim.schedulers import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR


@LRSchedulerConfig.register_subclass("linear_warmup_constant")
@dataclass
class LinearWarmupConstantSchedulerConfig(LRSchedulerConfig):
    """lr(step) = peak · (start_factor + (1 - start_factor) · min(step / num_warmup_steps, 1)) during warm-up.

    Avoid Everything: 1e-5 → 5e-5 over 5,000 steps (start_factor 0.2), then 5e-5 (`final_factor=None`). With
    `final_factor`, the rate then follows a cosine from peak to peak · final_factor at the last training step:
    a constant rate leaves the Δq head jittering at about its step size, which a short CPU run never averages out.
    """

    num_warmup_steps: int = 5000
    start_factor: float = 0.2
    final_factor: float | None = None

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        warmup = max(1, self.num_warmup_steps)
        start, final = self.start_factor, self.final_factor
        decay = max(1, num_training_steps - warmup)

        def lr_lambda(step: int) -> float:
            if step < warmup or final is None:
                return start + (1.0 - start) * min(step / warmup, 1.0)
            progress = min((step - warmup) / decay, 1.0)
            return final + (1.0 - final) * 0.5 * (1.0 + math.cos(math.pi * progress))

        return LambdaLR(optimizer, lr_lambda, -1)
