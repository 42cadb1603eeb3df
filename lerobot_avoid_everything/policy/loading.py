"""Loading a checkpoint for inference, as every caller that rolls a policy out needs it (the evaluation
runner, the real arm's reach loop, the Hub push): the policy in eval mode, deterministic, with the
checkpoint's own LeRobot pre/post-processors on the chosen device."""

from __future__ import annotations

from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy


def load_policy(path: str, device: str = "cpu"):
    """A checkpoint with its own LeRobot pre/post-processors: `(policy, preprocess, postprocess)`."""
    from lerobot.policies.factory import make_pre_post_processors

    cfg = AvoidEverythingConfig.from_pretrained(path)
    cfg.device = device
    policy = AvoidEverythingPolicy.from_pretrained(path, config=cfg).eval()
    policy.config.deterministic = True
    pre, post = make_pre_post_processors(
        policy.config, pretrained_path=path, preprocessor_overrides={"device_processor": {"device": device}}
    )
    return policy, pre, post
