"""What ROPE's corrections teach about progress (issue "The network itself collides less").

`python benchmarks/bench_correction_progress.py` rolls each checkpoint out (`finetune.rope.rollout`, 50 steps, the
network alone, fully observed) from random frames of "finetune_goal"'s nearest-goal data (seed 12, tabletop and
cubby) and, for every rollout that collides, compares its colliding step with the step ROPE would teach in its
place: the hinge's correction (`correct_configurations`) and the one that keeps progress
(`RopeConfig.correction_keeps_progress`). Progress is the gripper's distance to the target, the metric that judges
reaching. The same frames for every checkpoint (seed 0). Section "correction_progress" of RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import machine, write_section  # noqa: E402

from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT  # noqa: E402
from lerobot_avoid_everything.finetune.rope import RopeConfig  # noqa: E402

HORIZON = RopeConfig().horizon  # ROPE's rollouts, as fine-tuning makes them


def measure(ckpt: Path, dataset: tuple[Path, str], frames: int) -> dict[str, float]:
    """One table row: `ckpt`'s colliding steps from `frames` fixed frames of `dataset`, and both corrections of
    each (progress in cm toward the target's position, shares in %)."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.contract import OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
    from lerobot_avoid_everything.finetune.rope import correct_configurations, rollout
    from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy
    from lerobot_avoid_everything.task import pose_errors_batched

    root, repo_id = dataset
    ds = LeRobotDataset(repo_id, root=root)
    g = torch.Generator().manual_seed(0)
    batch = torch.utils.data.default_collate(
        [ds[i] for i in torch.randint(0, len(ds), (frames,), generator=g).tolist()]
    )
    torch.manual_seed(0)  # the network samples the scene's cloud at random: the same draws for every checkpoint
    out = rollout(AvoidEverythingPolicy.from_pretrained(ckpt), batch, HORIZON)
    hit = out["collided"].nonzero()[:, 0]
    steps = out["steps"][hit]
    prev, bad = out["states"][hit, steps - 1].double(), out["states"][hit, steps].double()
    cub, cyl = batch[OBS_SCENE_CUBOIDS][hit].double(), batch[OBS_SCENE_CYLINDERS][hit].double()
    target = batch[OBS_TARGET][hit].double()

    def cm(q):
        return 100 * pose_errors_batched(q, target)[0]

    row = {
        "frames": frames,
        "collided": len(hit),
        "step_rad": float((bad - prev).norm(dim=-1).median()),
        "step_progress_cm": float((cm(prev) - cm(bad)).median()),
        "step_away_pct": 100 * float((cm(bad) > cm(prev)).double().mean()),
    }
    for name, keep in (("hinge", False), ("keep", True)):
        fixed, ok = correct_configurations(bad, cub, cyl, RopeConfig(correction_keeps_progress=keep), target=target)
        farther = (cm(fixed) - cm(bad))[ok]
        row[f"{name}_corrected_pct"] = 100 * float(ok.double().mean())
        row[f"{name}_farther_cm"] = float(farther.median())
        row[f"{name}_farther_pct"] = 100 * float((farther > 0.1).double().mean())  # more than 1 mm farther
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=512, help="rollout starts per checkpoint")
    ap.add_argument("--checkpoint", action="append", default=[], help="LABEL=PATH, besides the shipped one")
    ap.add_argument("--work", type=Path, default=Path("outputs/bench_finetune_goal"), help="finetune_goal's data")
    args = ap.parse_args()
    from bench_finetune_goal import TWO, data

    dataset = data(args.work.resolve(), 160, 4, TWO, "nearest")
    checkpoints = {"pretrained (shipped)": CPU_CHECKPOINT}
    for spec in args.checkpoint:
        label, _, path = spec.rpartition("=")  # a label may hold "=" ("r = 0.5"), a path seldom does
        if not label or not (Path(path) / "config.json").is_file():
            raise SystemExit(f"--checkpoint {spec!r}: expected LABEL=PATH to a checkpoint folder")
        checkpoints[label] = Path(path)
    rows = []
    for label, ckpt in checkpoints.items():
        r = measure(ckpt, dataset, args.frames)
        print(label, r, flush=True)
        rows.append(
            f"| {label} | {r['collided']} of {r['frames']} | {r['step_rad']:.3f} | {r['step_progress_cm']:.2f} |"
            f" {r['step_away_pct']:.0f} | {r['hinge_corrected_pct']:.0f} | {r['hinge_farther_cm']:+.2f} |"
            f" {r['hinge_farther_pct']:.0f} | {r['keep_corrected_pct']:.0f} | {r['keep_farther_cm']:+.2f} |"
            f" {r['keep_farther_pct']:.0f} |"
        )
    extra = "".join(f" --checkpoint '{k}=<path>'" for k in list(checkpoints)[1:])
    md = f"""## What ROPE's corrections teach about progress (issue "The network itself collides less")

Machine: {machine()}. Command: `python benchmarks/bench_correction_progress.py --frames {args.frames}{extra}`.
Each checkpoint rolled out for up to {HORIZON} steps (ROPE's rollouts: the network alone, fully observed) from the same
{args.frames} random frames of "finetune_goal"'s nearest-goal data (seed 12). For every rollout that collides
(sphere model), its colliding step against the correction ROPE would put in its place. Progress: how much nearer
the step brings the gripper to the target's position (median); farther: how much farther from the target the
correction leaves it than the colliding step did (median over the corrections made; share: more than 1 mm).

| checkpoint | rollouts that collide | colliding step, rad (median) | its progress, cm | steps moving away % | hinge: corrected % | hinge: farther, cm | hinge: farther % | keeping progress: corrected % | keeping progress: farther, cm | keeping progress: farther % |
|---|---|---|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}
"""
    write_section("correction_progress", md)
    print(md)


if __name__ == "__main__":
    main()
