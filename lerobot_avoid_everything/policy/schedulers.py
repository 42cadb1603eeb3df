"""The paper's learning-rate schedule as a LeRobot scheduler: linear warm-up from a start rate, then constant."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.optim.schedulers import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR


@LRSchedulerConfig.register_subclass("linear_warmup_constant")
@dataclass
class LinearWarmupConstantSchedulerConfig(LRSchedulerConfig):
    """lr(step) = peak · (start_factor + (1 - start_factor) · min(step / num_warmup_steps, 1)).

    Avoid Everything: 1e-5 → 5e-5 over 5,000 steps (start_factor 0.2), then 5e-5.
    """

    num_warmup_steps: int = 5000
    start_factor: float = 0.2

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        warmup = max(1, self.num_warmup_steps)
        start = self.start_factor

        def lr_lambda(step: int) -> float:
            return start + (1.0 - start) * min(step / warmup, 1.0)

        return LambdaLR(optimizer, lr_lambda, -1)
