"""Weight-space interpolation between a checkpoint and a fine-tuning of it (WiSE-FT: Wortsman et al., "Robust
fine-tuning of zero-shot models", CVPR 2022): every weight `(1 - alpha) * base + alpha * finetuned`.

Why here: ROPE fine-tunes on the families of its data, and a family it does not see can lose what the base
checkpoint knew (RESULTS "ship_check": dresser). Fine-tunings that start from one checkpoint stay in one basin, so
the points between them are networks too, and WiSE-FT found them keeping the base's robustness to what the
fine-tuning data lacks while keeping most of the fine-tuning's gain. `alpha` is chosen on validation problems
(`benchmarks/bench_finetune_interpolate.py`), never on test ones. Measured here (RESULTS "ship_check_interpolate"), it
gives back a third of that dresser loss and keeps the cubby gains, which is not enough to ship it.

`python -m lerobot_avoid_everything.finetune.interpolate BASE FINETUNED --alpha A --out DIR` writes a complete
checkpoint folder (`policy.loading.CHECKPOINT_FILES`): the fine-tuned one's configuration and processors, the
interpolated weights, and `interpolation.json` saying what it is.
"""

from __future__ import annotations

import filecmp
import json
import shutil
import sys
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import Tensor

from lerobot_avoid_everything._cli import ArgumentParser, error_text, fail
from lerobot_avoid_everything.policy.loading import CHECKPOINT_FILES, resolve_checkpoint

WEIGHTS = "model.safetensors"


def interpolate_state(base: dict[str, Tensor], finetuned: dict[str, Tensor], alpha: float) -> dict[str, Tensor]:
    """`(1 - alpha) * base + alpha * finetuned` for every floating tensor (BatchNorm's running statistics too);
    the others, BatchNorm's batch counters, are the fine-tuned one's. Raises ValueError naming the first key the
    two disagree on in name, shape or type."""
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1] (0: the base, 1: the fine-tuned), got {alpha}")
    if base.keys() != finetuned.keys():
        only = sorted(base.keys() ^ finetuned.keys())
        raise ValueError(f"the checkpoints hold different weights: {only[0]!r} is in only one of them")
    out = {}
    for key, a in base.items():
        b = finetuned[key]
        if a.shape != b.shape or a.dtype != b.dtype:
            raise ValueError(
                f"weight {key!r} differs in shape or type: {tuple(a.shape)} {a.dtype} against {tuple(b.shape)} {b.dtype}"
            )
        if a.is_floating_point() and alpha < 1.0:
            out[key] = a if alpha == 0.0 else torch.lerp(a, b, alpha).contiguous()
        else:
            out[key] = b
    return out


def interpolate_checkpoint(base: str | Path, finetuned: str | Path, alpha: float, out: str | Path) -> Path:
    """A checkpoint folder at `out` between `base` and `finetuned` (folders or Hub ids). The two must share their
    processors' files byte for byte: the weights are only comparable under the same normalisation."""
    base_dir = Path(resolve_checkpoint(base, "base"))
    tuned_dir = Path(resolve_checkpoint(finetuned, "finetuned"))
    processors = sorted(p.name for p in tuned_dir.glob("policy_*processor*"))
    for name in processors:
        if not (base_dir / name).is_file() or not filecmp.cmp(base_dir / name, tuned_dir / name, shallow=False):
            raise ValueError(
                f"the checkpoints' {name} differ (or the base lacks it): interpolating weights trained under"
                " different normalisations gives neither network"
            )
    state = interpolate_state(load_file(base_dir / WEIGHTS), load_file(tuned_dir / WEIGHTS), float(alpha))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in sorted({*CHECKPOINT_FILES, *processors} - {WEIGHTS}):
        shutil.copyfile(tuned_dir / name, out / name)
    save_file(state, out / WEIGHTS)
    record = {"method": "WiSE-FT weight interpolation", "base": str(base), "finetuned": str(finetuned)}
    (out / "interpolation.json").write_text(json.dumps({**record, "alpha": float(alpha)}, indent=1) + "\n")
    return out


def main() -> None:
    prog = "python -m lerobot_avoid_everything.finetune.interpolate"
    ap = ArgumentParser(
        prog=prog,
        description="Write the checkpoint whose every weight is (1 - alpha) x BASE + alpha x FINETUNED (WiSE-FT).",
    )
    ap.add_argument("base", help="the checkpoint that was fine-tuned (a pretrained_model folder or a Hub id)")
    ap.add_argument("finetuned", help="its fine-tuning")
    ap.add_argument("--alpha", type=float, required=True, help="0: the base, 1: the fine-tuned")
    ap.add_argument("--out", type=Path, required=True, help="the folder to write the checkpoint to")
    args = ap.parse_args()
    try:
        out = interpolate_checkpoint(args.base, args.finetuned, args.alpha, args.out)
    except ValueError as exc:
        fail(prog, error_text(exc))
    sys.stdout.write(f"{out}\n")


if __name__ == "__main__":
    main()
