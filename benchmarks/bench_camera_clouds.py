"""Priors for what the camera misses (issue "The network itself collides less", item 4): fine-tuning the shipped
checkpoint on camera-like partial clouds, against the same fine-tuning on whole surfaces.

`python benchmarks/bench_camera_clouds.py` generates expert data (tabletop and cubby, seed 0: the shipped run's
own recipe, fewer scenes), fine-tunes a copy of the shipped checkpoint with `lerobot-train --policy.path`
(behaviour cloning and the collision loss) for each of `--lrs` (held for the run) and each
`--policy.camera_cloud_share` of `--shares` (0 is the control: the same data, steps and rate on whole surfaces), and evaluates them and
the shipped one, the network alone, on the guard benchmark's test problems (seed 33000): from the depth camera
and fully observed. Everything lands under `outputs/bench_camera_clouds/` (a rerun reuses what is finished) and
in RESULTS.md, section "camera_clouds".
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import machine, write_section  # noqa: E402
from bench_finetune import held_lr, run_once  # noqa: E402
from bench_finetune_goal import GUARD_RESULTS  # noqa: E402
from bench_guard import SEED as TEST_SEED  # noqa: E402
from bench_guard import TYPES, _rate  # noqa: E402
from bench_guard import evaluate as run_eval  # noqa: E402

from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT  # noqa: E402

FAMILIES = ("cubby", "tabletop")


def shipped_evals(family: str, obs: str) -> list[Path]:
    return [GUARD_RESULTS / f"{family}_{obs}", FINETUNE_WORK / "eval" / f"shipped_{family}_{obs}"]


DATA_SEED = 0  # the shipped run's data seed
FINETUNE_WORK = Path("outputs/bench_finetune_goal").resolve()  # bench_finetune_goal's default work folder


def data(
    root: Path,
    scenes: int,
    family: str = "tabletop,cubby",
    expert: dict | None = None,
    goal_rule: str = "least_blocked",
) -> tuple[Path, str]:
    """Expert data of `family` on `scenes` scenes (seed 0, 4 problems each) at `root`, built once; `expert`:
    `ExpertConfig` fields other than the default's; `goal_rule`: the goal each problem is planned to
    (`task.GOAL_RULES`)."""
    from lerobot_avoid_everything.data.generation import GenerationConfig, build

    repo_id = f"local/{root.parent.name}_{root.name}"
    wanted = {"family": family, "num_scenes": scenes, "expert": dict(expert or {}), "goal_rule": goal_rule}
    made = root / "meta" / "avoid_everything.json"
    if made.exists():  # a folder is reused, so it must hold what was asked for (another --scenes: another --work)
        held = {k: json.loads(made.read_text())["generation"].get(k) for k in wanted}
        if held != wanted:
            raise SystemExit(f"{root} holds data of {held}, not {wanted}: pass another --work")
    if not (root / "meta" / "info.json").exists():
        cfg = GenerationConfig(
            family=family,
            num_scenes=scenes,
            problems_per_scene=4,
            seed=DATA_SEED,
            expert=wanted["expert"],
            goal_rule=goal_rule,
        )
        build(cfg, root, repo_id, workers=2, progress=False)  # one planner per core
    return root, repo_id


def train(dataset: tuple[Path, str], out: Path, steps: int, lr: str, flags: list[str]) -> tuple[Path, float]:
    """`lerobot-train` from the shipped checkpoint on the dataset's train split, the rate held at `lr`, with
    `flags` added; the checkpoint and the wall seconds."""
    root, repo_id = dataset
    lo, hi = (int(x) for x in json.loads((root / "meta" / "info.json").read_text())["splits"]["train"].split(":"))
    cmd = [
        str(Path(sys.executable).with_name("lerobot-train")),  # the interpreter's own environment
        f"--policy.path={CPU_CHECKPOINT}",
        *flags,
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        *held_lr(lr),
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--dataset.episodes=[{','.join(str(i) for i in range(lo, hi))}]",
        f"--steps={steps}",
        "--batch_size=64",
        f"--save_freq={steps}",
        "--log_freq=100",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--output_dir={out}",
    ]
    seconds = run_once(cmd, out / "bench_done.json", f"lerobot-train ({' '.join([*flags, f'--steps={steps}', lr])})")
    return out / "checkpoints" / "last" / "pretrained_model", seconds


def row(label: str, minutes: str, episodes: list[dict], depth: bool) -> str:
    by_type = [_rate([e for e in episodes if e["problem_type"] == t], "success") for t in TYPES]
    cells = [label, str(len(episodes)), *by_type, _rate(episodes, "success"), _rate(episodes, "reached")]
    cells += [_rate(episodes, "sphere_collision")]
    if depth:
        cells += [_rate(episodes, "seen_collision"), _rate(episodes, "unseen_collision_only")]
    return "| " + " | ".join([*cells, minutes]) + " |"


def head(depth: bool) -> str:
    cols = ["checkpoint", "n", *(f"{t} success %" for t in TYPES), "all success %", "reached %", "collision %"]
    if depth:
        cols += ["with seen geometry %", "with unseen geometry only %"]
    cols.append("fine-tune minutes (2 cores)")
    return "| " + " | ".join(cols) + " |\n" + "|---" * len(cols) + "|"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shares", type=float, nargs="+", default=[0.0, 0.5])
    ap.add_argument("--scenes", type=int, default=600)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--lrs", nargs="+", default=["1e-4", "1e-5"], help="each held for the whole run")
    ap.add_argument("--problems", type=int, default=100, help="test problems per family and observation")
    ap.add_argument("--work", type=Path, default=Path("outputs/bench_camera_clouds"))
    args = ap.parse_args()
    work = args.work.resolve()
    dataset = data(work / "data", args.scenes)
    checkpoints = [("pretrained (shipped)", CPU_CHECKPOINT, 0.0, "shipped")]
    for lr in args.lrs:
        for share in args.shares:
            name = f"share_{share:g}_lr_{lr}"
            ckpt, seconds = train(dataset, work / name, args.steps, lr, [f"--policy.camera_cloud_share={share}"])
            checkpoints.append((f"lr {lr}, camera_cloud_share = {share:g}", ckpt, seconds / 60, name))
    sections = []
    for obs in ("depth", "scene"):
        for family in FAMILIES:
            rows = []
            for label, ckpt, minutes, name in checkpoints:
                out = work / "eval" / f"{name}_{family}_{obs}"
                if name == "shipped":  # the same evaluation as the guard's and finetune_goal's, where one exists
                    kept = [d for d in shipped_evals(family, obs) if (d / "results.json").exists()]
                    out = kept[0] if kept else out
                r = run_eval(str(ckpt), family, obs, args.problems, ("policy",), out)
                rows.append(row(label, f"{minutes:.0f}", r["methods"]["policy"]["episodes"], obs == "depth"))
            title = "from the depth camera" if obs == "depth" else "fully observed (the scene's primitives)"
            sections.append(f"### {family}, {title}\n\n{head(obs == 'depth')}\n" + "\n".join(rows))
    root = dataset[0]
    episodes = json.loads((root / "meta" / "info.json").read_text())["total_episodes"]
    md = f"""## Priors for what the camera misses: fine-tuning on camera-like clouds (issue "The network itself collides less")

Machine: {machine()}. Command: `python benchmarks/bench_camera_clouds.py --shares {" ".join(f"{s:g}" for s in args.shares)}
--scenes {args.scenes} --steps {args.steps} --lrs {" ".join(args.lrs)} --problems {args.problems}`. Data: {episodes:,} expert episodes on
{args.scenes} tabletop and cubby scenes (seed {DATA_SEED}, the shipped run's; its train split). Each fine-tune:
`lerobot-train --policy.path=<shipped> --policy.camera_cloud_share=S --steps={args.steps} --batch_size=64`, the
learning rate held (the shipped run ended at 1e-5); S = 0 is the control (the same data, steps and rate, whole
surfaces only). With S > 0
that share of the training clouds is what the env's randomised camera would see of the scene
(`geometry.camera`, checked against the rendered camera in "clouds"); the collision loss reads the whole scene.
Test: the guard benchmark's problems (seed {TEST_SEED}, {args.problems} per family), the network alone, the 70-step
protocol; from the depth camera, a collision is with seen geometry when a colliding sphere lies within 1 cm of a
cloud point. Brackets: 95 % Wilson intervals.

{(chr(10) * 2).join(sections)}
"""
    write_section("camera_clouds", md)
    print(md)


if __name__ == "__main__":
    main()
