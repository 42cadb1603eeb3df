"""Loading a checkpoint for inference, as every caller that rolls a policy out needs it (the evaluation
runner, the real arm's reach loop, the Hub push): the policy in eval mode, deterministic, with the
checkpoint's own LeRobot pre/post-processors on the chosen device. `resolve_checkpoint` is the check every
command runs before any work: a local folder or a Hub id, holding every file a checkpoint needs."""

from __future__ import annotations

import json
import re
from pathlib import Path

from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

# What `save_pretrained` and LeRobot's processors write, and what loading needs.
CHECKPOINT_FILES = ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json")
_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")


def resolve_checkpoint(path: str | Path, key: str = "policy_path") -> str:
    """The local folder of the checkpoint `path` names: a `pretrained_model` folder, or a Hub model id fetched
    into the Hub cache. Raises ValueError naming `key` if it is neither, cannot be fetched, or lacks a file of
    `CHECKPOINT_FILES` or is not an `avoid_everything` policy, so a command fails before any work."""
    text = str(path)
    local = Path(text).expanduser()
    if not local.exists():
        if not _HUB_ID.match(text):
            raise ValueError(f"`{key}` {text} does not exist (a checkpoint's pretrained_model folder or a Hub id)")
        from huggingface_hub import snapshot_download

        try:
            local = Path(snapshot_download(text, allow_patterns=["*.json", "*.safetensors", "*.md"]))
        except Exception as exc:  # offline, unknown repo, no access: all mean the same to the user
            raise ValueError(
                f"`{key}` {text} is not a local folder and could not be fetched from the Hub"
                f" ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"
            ) from None
    if not local.is_dir():
        raise ValueError(f"`{key}` {text} is a file: pass a checkpoint's pretrained_model folder")
    if not (local / "config.json").is_file():
        raise ValueError(f"`{key}` {text} has no config.json: pass a checkpoint's pretrained_model folder")
    try:
        kind = json.loads((local / "config.json").read_text()).get("type")
    except (ValueError, AttributeError):
        raise ValueError(f"`{key}` {text}: config.json is not a policy configuration") from None
    if kind != "avoid_everything":
        raise ValueError(f"`{key}` {text} holds a {kind!r} policy, not an avoid_everything one")
    missing = [name for name in CHECKPOINT_FILES if not (local / name).is_file()]
    if missing:
        raise ValueError(
            f"`{key}` {text} is not a complete checkpoint: it lacks {', '.join(missing)}"
            " (pass a checkpoint's pretrained_model folder)"
        )
    return str(local)


def load_policy(path: str, device: str = "cpu", guard: bool | None = None):
    """A checkpoint (a folder or a Hub id, see `resolve_checkpoint`) with its own LeRobot pre/post-processors:
    `(policy, preprocess, postprocess)`. `guard` overrides the checkpoint's `guard` setting (None keeps it)."""
    from lerobot.policies.factory import make_pre_post_processors

    path = resolve_checkpoint(path)

    cfg = AvoidEverythingConfig.from_pretrained(path)
    cfg.device = device
    policy = AvoidEverythingPolicy.from_pretrained(path, config=cfg).eval()
    policy.config.deterministic = True
    if guard is not None:
        policy.config.guard = bool(guard)
    pre, post = make_pre_post_processors(
        policy.config, pretrained_path=path, preprocessor_overrides={"device_processor": {"device": device}}
    )
    return policy, pre, post
