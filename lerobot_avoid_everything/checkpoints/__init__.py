"""Checkpoints shipped inside the package, loadable offline by `--policy.path` (LeRobot) or `load_policy`.

- `CPU_CHECKPOINT`: the CPU preset trained on 2 cores on mixed tabletop + cubby expert data by the recipe of
  `configs/train_cpu.json` (model card, with its evaluation, in the folder's README.md).

`python -m lerobot_avoid_everything.checkpoints` prints its path.
"""

from __future__ import annotations

from pathlib import Path

CPU_CHECKPOINT = Path(__file__).resolve().parent / "cpu_tabletop_cubby"


def cpu_checkpoint() -> Path:
    """The shipped CPU checkpoint's `pretrained_model` folder; a clear error if the install lacks it."""
    if not (CPU_CHECKPOINT / "model.safetensors").is_file():
        raise FileNotFoundError(
            f"the shipped checkpoint is missing from {CPU_CHECKPOINT} (a source checkout without its data?)"
        )
    return CPU_CHECKPOINT
