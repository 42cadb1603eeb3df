"""Pre/post-processing pipelines of the Avoid Everything policy (LeRobot's defaults).

Normalisation is the identity for every feature (joints are normalised by the fixed limits inside the
model); the pipelines add the batch dimension, move tensors to the policy's device and back.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig


def make_avoid_everything_pre_post_processors(
    config: AvoidEverythingConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
