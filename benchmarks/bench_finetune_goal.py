"""Fine-tuning the shipped checkpoint (issue "The network itself collides less"): each stage, per family and type.

`python benchmarks/bench_finetune_goal.py` generates fine-tuning data (seed 12: tabletop and cubby scenes, or all four
families for the stages that say so), fine-tunes copies of the shipped checkpoint with `python -m
lerobot_avoid_everything.finetune` (`--stages`: ROPE alone, conservative DAgger alone, DAgger then ROPE, ROPE from
camera views, ROPE at r = 0.5 or 0.2 on all four families, the stages on data planned to the nearest goal, and ROPE
whose corrections keep progress on nearest-goal or four-family data, with rollouts handed the data's or the test's
goal; the learning rate held at 1e-4), picks each stage's
checkpoint on validation problems of their own seed (34000, the stage's families: fewest sphere collisions, pooled,
among the checkpoints at least as successful as the shipped one), and evaluates the shipped checkpoint and each
stage's pick on the guard benchmark's test problems (seed 33000, 100 per family): fully observed on all four
families, from the depth camera on tabletop and cubby, the network alone. OctoMap + RRTConnect (depth) and the
expert (merged cubby, dresser) stand beside them. Everything lands under `outputs/bench_finetune_goal/` (a
rerun reuses what is finished) and in RESULTS.md, section `--section` ("finetune_goal"; the camera stage's run:
"finetune_camera").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import NamedTuple

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import machine, write_section  # noqa: E402
from bench_finetune import finetune, held_lr  # noqa: E402
from bench_guard import SEED as TEST_SEED  # noqa: E402
from bench_guard import TYPES, _rate  # noqa: E402
from bench_guard import evaluate as run_eval  # noqa: E402
from lerobot.common.train_utils import get_step_checkpoint_dir  # noqa: E402

from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT  # noqa: E402

GUARD_RESULTS = (
    Path(__file__).resolve().parents[1] / "outputs" / "bench_guard" / "guard"
)  # bench_guard's evaluations of the shipped checkpoint
VALIDATION_SEED = 34000  # never training data (small seeds) nor test problems (33000)
DATA_SEED = 12
FAMILIES = ("tabletop", "cubby", "merged_cubby", "dresser")
DEPTH_FAMILIES = ("tabletop", "cubby")
VALIDATION_FAMILIES = ("tabletop", "cubby")

COMMON = ["--batch_size=32", "--rope.rollout_batch_size=128", *held_lr("1e-4")]
DAGGER = ["--dagger.expert=conservative", "--dagger.workers=2", "--dagger.rollouts_per_round=128"]
TWO = ",".join(VALIDATION_FAMILIES)
ALL = ",".join(FAMILIES)


class Stage(NamedTuple):
    label: str
    flags: list[str]
    families: str  # of its data and of its validation problems
    goal_rule: str = "least_blocked"  # of its data (`task.GOAL_RULES`)


STAGES = {  # key: Stage
    "rope": Stage("ROPE r = 0.5", ["--method=rope", "--rope.ratio=0.5"], TWO),
    "dagger": Stage("DAgger (2 cm expert)", ["--method=dagger", *DAGGER, "--dagger.rounds=2"], TWO),
    "dagger_rope": Stage(
        "DAgger (2 cm), then ROPE r = 0.5", ["--method=dagger_rope", *DAGGER, "--rope.ratio=0.5"], TWO
    ),
    # Half the rollouts from a camera's view of their scene and half the training clouds camera views: the
    # corrections are of the collisions the network makes from depth (`finetune.rope.rollout`).
    "rope_camera": Stage(
        "ROPE r = 0.5, camera_cloud_share = 0.5",
        ["--method=rope", "--rope.ratio=0.5", "--policy.camera_cloud_share=0.5"],
        TWO,
    ),
    # "recipe_levers" found ROPE on all four families the best buy per hour; r = 0.2 is the paper's choice, which
    # keeps the reach that r = 0.5 trades away (appendix H).
    "rope_four": Stage("ROPE r = 0.5, four families", ["--method=rope", "--rope.ratio=0.5"], ALL),
    "rope_four_r02": Stage("ROPE r = 0.2, four families", ["--method=rope", "--rope.ratio=0.2"], ALL),
    # "collision_anatomy": the network's collisions are the hand grazing an opening's edge by millimetres;
    # corrections cleared by 1 cm (not 1 mm) teach it a margin there.
    "rope_four_clear1cm": Stage(
        "ROPE r = 0.5, four families, corrections 1 cm clear",
        ["--method=rope", "--rope.ratio=0.5", "--rope.clearance=0.01"],
        ALL,
    ),
    # "expert_margin": imitation on data planned to the default (least-blocked) goals pulls the network into
    # straight lines and cubby walls; these stages take their rollout starts, goals and imitation part from data
    # planned to the nearest goal, the shipped run's rule.
    "rope_nearest_r02": Stage("ROPE r = 0.2, nearest-goal data", ["--method=rope", "--rope.ratio=0.2"], TWO, "nearest"),
    "rope_nearest": Stage("ROPE r = 0.5, nearest-goal data", ["--method=rope", "--rope.ratio=0.5"], TWO, "nearest"),
    # ROPE's stop-short trade: Algorithm 1 imitates only the samples whose rollouts stay clear, so the states the
    # network fails from are taught only by corrections that push it back (`RopeConfig.keep_collided_samples`).
    "rope_nearest_keep": Stage(
        "ROPE r = 0.5, nearest-goal data, collided samples imitated too",
        ["--method=rope", "--rope.ratio=0.5", "--rope.keep_collided_samples=true"],
        TWO,
        "nearest",
    ),
    # The hinge alone moves the hand away from the target (RESULTS "correction_progress"): corrections that keep
    # the colliding step's progress (`RopeConfig.correction_keeps_progress`).
    "rope_nearest_progress": Stage(
        "ROPE r = 0.5, nearest-goal data, corrections keep progress",
        ["--method=rope", "--rope.ratio=0.5", "--rope.correction_keeps_progress=true"],
        TWO,
        "nearest",
    ),
    # The same corrections on all four families' default data: the nearest-goal stage, fine-tuned on tabletop and
    # cubby alone, loses dresser success ("ship_check"), and its rollouts are handed nearest goals where every test
    # hands the policy the least-blocked one (`task.choose_goal`).
    "rope_four_progress": Stage(
        "ROPE r = 0.5, four families, corrections keep progress",
        ["--method=rope", "--rope.ratio=0.5", "--rope.correction_keeps_progress=true"],
        ALL,
    ),
    # The nearest-goal stage's data, of all four families: its cubby gains kept (nearest-goal demonstrations go
    # around), dresser in the data ("ship_check": the two-family stage loses dresser success).
    "rope_four_nearest_progress": Stage(
        "ROPE r = 0.5, four families' nearest-goal data, corrections keep progress",
        ["--method=rope", "--rope.ratio=0.5", "--rope.correction_keeps_progress=true"],
        ALL,
        "nearest",
    ),
    # The nearest-goal stage with its rollouts handed the goal every test hands (`task.choose_goal`'s default,
    # `RopeConfig.rollout_goal_rule`), the imitation part still the data's goal: is the goal mismatch what stops
    # validation improving while ROPE's own rollouts do?
    "rope_nearest_progress_test_goals": Stage(
        "ROPE r = 0.5, nearest-goal data, corrections keep progress, rollouts handed the test's goal",
        [
            "--method=rope",
            "--rope.ratio=0.5",
            "--rope.correction_keeps_progress=true",
            "--rope.rollout_goal_rule=least_blocked",
        ],
        TWO,
        "nearest",
    ),
    # The test-goal stage with merged cubby and dresser demonstrations in its imitation part: fine-tuned on tabletop
    # and cubby alone it loses merged cubby's task-oriented problems ("ship_check_interpolate_test_goals") and
    # dresser success, while rolling out all four families spreads the corrections thin
    # ("finetune_four_nearest_progress"). Its corrections stay tabletop's and cubby's (`rollout_families`).
    "rope_four_nearest_progress_test_goals_two_rolled": Stage(
        "ROPE r = 0.5, four families' nearest-goal data, tabletop and cubby rolled out, corrections keep progress,"
        " rollouts handed the test's goal",
        [
            "--method=rope",
            "--rope.ratio=0.5",
            "--rope.correction_keeps_progress=true",
            "--rope.rollout_goal_rule=least_blocked",
            f"--rope.rollout_families={TWO}",
        ],
        ALL,
        "nearest",
    ),
    # The same with merged cubby rolled out too, dresser still imitated only: the two-rolled stage's one failing row
    # is merged cubby's task-oriented problems ("ship_check_four_two_rolled"), where no correction carried the
    # test's goal and every demonstration the nearest one.
    "rope_four_nearest_progress_test_goals_three_rolled": Stage(
        "ROPE r = 0.5, four families' nearest-goal data, tabletop, cubby and merged cubby rolled out, corrections"
        " keep progress, rollouts handed the test's goal",
        [
            "--method=rope",
            "--rope.ratio=0.5",
            "--rope.correction_keeps_progress=true",
            "--rope.rollout_goal_rule=least_blocked",
            f"--rope.rollout_families={TWO},merged_cubby",
        ],
        ALL,
        "nearest",
    ),
    # The two-rolled stage with its rollouts handed the data's goal: on merged cubby's task-oriented problems the
    # stages whose rollouts get the test's goal lose reach (the hand within 1 cm and 15 degrees of the target: 64 %
    # shipped, 23-33 % after them), where the data-goal stage ("ship_check_interpolate") keeps it (51 %); that stage
    # lost dresser, which the two-rolled stage's four-family imitation held.
    "rope_four_nearest_progress_two_rolled": Stage(
        "ROPE r = 0.5, four families' nearest-goal data, tabletop and cubby rolled out, corrections keep progress",
        [
            "--method=rope",
            "--rope.ratio=0.5",
            "--rope.correction_keeps_progress=true",
            f"--rope.rollout_families={TWO}",
        ],
        ALL,
        "nearest",
    ),
    "dagger_nearest": Stage(
        "DAgger (2 cm), nearest-goal data", ["--method=dagger", *DAGGER, "--dagger.rounds=2"], TWO, "nearest"
    ),
    "dagger_rope_nearest": Stage(
        "DAgger (2 cm), then ROPE r = 0.5, nearest-goal data",
        ["--method=dagger_rope", *DAGGER, "--rope.ratio=0.5"],
        TWO,
        "nearest",
    ),
}


CAMERA_NOTE = """ With `camera_cloud_share = 0.5`, half of ROPE's rollouts observe what the env's
randomised depth camera would see of their scene (`geometry.camera`, one view per rollout) and half the training
clouds are such views; collisions are judged and corrected against the whole scene."""


def data(
    work: Path, scenes: int, problems: int, family: str = TWO, goal_rule: str = "least_blocked"
) -> tuple[Path, str]:
    """The fine-tuning data of `family`, planned to `goal_rule`'s goals (`task.GOAL_RULES`), built once."""
    from lerobot_avoid_everything.data.generation import GenerationConfig, build

    name = "data" if family == TWO else "data_" + family.replace(",", "_")
    root = work / (name if goal_rule == "least_blocked" else f"{name}_{goal_rule}")
    repo_id = "local/bench_finetune_goal"
    built = root / "meta" / "avoid_everything.json"
    if built.exists():  # the folder's name does not say its size: another size there is refused, not reused
        gen = json.loads(built.read_text())["generation"]
        if (gen["num_scenes"], gen["problems_per_scene"]) != (scenes, problems):
            raise SystemExit(
                f"{root} holds {gen['num_scenes']} scenes x {gen['problems_per_scene']} problems, not {scenes} x"
                f" {problems}: pass another --work"
            )
    if not (root / "meta" / "info.json").exists():
        cfg = GenerationConfig(
            family=family, num_scenes=scenes, problems_per_scene=problems, seed=DATA_SEED, goal_rule=goal_rule
        )
        build(cfg, root, repo_id, progress=False)
    return root, repo_id


def pooled(results: list[dict], method: str = "policy") -> dict:
    eps = [e for r in results for e in r["methods"][method]["episodes"]]
    n = len(eps)
    return {
        "episodes": eps,
        "success_pct": 100.0 * sum(e["success"] for e in eps) / n,
        "collision_pct": 100.0 * sum(e["sphere_collision"] for e in eps) / n,
    }


def validate(ckpt: Path, out: Path, n: int, families: str = TWO) -> dict:
    """The checkpoint on `n` validation problems per family of `families`, pooled."""
    return pooled(
        [
            run_eval(str(ckpt), f, "scene", n, ("policy",), out / f"{f}_validation", VALIDATION_SEED)
            for f in families.split(",")
        ]
    )


def choose(validation: dict[float, dict], floor: float | None = None) -> float | None:
    """Fewest pooled sphere collisions among the checkpoints at least as successful as the shipped one (`floor`,
    its success %; by default step 0's), the smaller key on a tie; None where none is."""
    floor = validation[0]["success_pct"] if floor is None else floor
    eligible = [s for s, v in validation.items() if v["success_pct"] >= floor]
    return min(eligible, key=lambda s: (validation[s]["collision_pct"], s)) if eligible else None


def row(label: str, minutes: str, episodes: list[dict]) -> str:
    by_type = [_rate([e for e in episodes if e["problem_type"] == t], "success") for t in TYPES]
    cells = [label, str(len(episodes)), *by_type, _rate(episodes, "success"), _rate(episodes, "reached")]
    cells += [_rate(episodes, "sphere_collision"), _rate(episodes, "mesh_collision"), minutes]
    return "| " + " | ".join(cells) + " |"


HEAD = (
    "| checkpoint | n | " + " | ".join(f"{t} success %" for t in TYPES) + " | all success % | reached % |"
    " collision % (spheres) | collision % (meshes) | fine-tune minutes (2 cores) |\n" + "|---" * 10 + "|"
)


def run_stage(key: str, args, work: Path) -> tuple[tuple, dict[int, dict]]:
    """Fine-tune one stage on its families' data (both reused when finished), validate its checkpoints and the
    shipped one on those families, pick one: `((label, checkpoints, minutes, updates), validation by updates)`;
    checkpoints and minutes (the run's wall time up to each) by updates."""
    label, flags, families, goal_rule = STAGES[key]
    dataset = data(work, args.scenes, args.problems_per_scene, families, goal_rule)
    out = work / key
    flags = [*COMMON, *flags, f"--steps={args.updates}", f"--save_freq={args.every}"]
    if "--method=dagger" in flags:  # two rounds
        flags.append(f"--dagger.steps_per_round={args.updates // 2}")
    elif "--method=dagger_rope" in flags:  # one round, then ROPE
        flags.append(f"--dagger.steps_per_round={args.updates // 3}")
    print(f"fine-tuning: {label}", flush=True)
    _, seconds, _ = finetune(CPU_CHECKPOINT, dataset, out, flags)
    steps = {0: CPU_CHECKPOINT}
    for s in range(args.every, args.updates + 1, args.every):
        steps[s] = get_step_checkpoint_dir(out, args.updates, s) / "pretrained_model"
    log = {e["step"]: e["elapsed_s"] / 60 for e in json.loads((out / "finetune_log.json").read_text())}
    minutes = {s: log.get(s, seconds / 60) if s else 0.0 for s in steps}
    validation = {
        s: validate(c, work / "eval" / ("shipped" if s == 0 else f"{key}_{s}"), args.validation_problems, families)
        for s, c in steps.items()
    }
    chosen = choose(validation)
    return (label, steps, minutes, chosen), validation


def _shown(key: str, label: str, steps: dict, chosen: int) -> list[tuple[int, str]]:
    """`(updates, row label)` of a stage's rows: its pick, and its last checkpoint where the pick is another."""
    if key == "shipped":
        return [(0, label)]
    last = max(steps)
    shown = [(chosen, f"{label}, {chosen} updates")] if chosen else []  # 0: the shipped row already stands
    if chosen != last:
        why = "the shipped checkpoint kept" if chosen == 0 else "not chosen"
        shown.append((last, f"{label}, {last} updates (last; {why})"))
    return shown


def test_tables(args, work: Path, stages: dict[str, tuple]) -> list[str]:
    """One table per family and observation: every stage's pick on the test problems, and its last checkpoint
    where the pick is another (what the stage did, even where the rule keeps the shipped one), with a baseline."""
    sections = []
    for obs, families in (("scene", FAMILIES), ("depth", DEPTH_FAMILIES)):
        for family in families:
            rows = []
            for key, (label, steps, minutes, chosen) in stages.items():
                for step, text in _shown(key, label, steps, chosen):
                    name = "shipped" if step == 0 else f"{key}_{step}"
                    out = work / "eval" / f"{name}_{family}_{obs}"
                    if step == 0 and (GUARD_RESULTS / f"{family}_{obs}").exists():
                        out = GUARD_RESULTS / f"{family}_{obs}"  # the same evaluation: the guard section's problems
                    r = run_eval(str(steps[step]), family, obs, args.problems, ("policy",), out)
                    rows.append(row(text, f"{minutes[step]:.0f}", r["methods"]["policy"]["episodes"]))
            if obs == "depth" and args.octomap_problems:
                # OctoMap's 50 problems of the guard section (the first 50 of the same seed): ~8 s each here.
                octomap = GUARD_RESULTS / f"{family}_octomap"
                octomap = octomap if octomap.exists() else work / "eval" / f"octomap_{family}"
                base = ("octomap_rrtconnect", args.octomap_problems, octomap)
            elif family in ("merged_cubby", "dresser"):
                base = ("expert", args.problems, work / "eval" / f"expert_{family}")
            else:
                base = None
            if base:
                method, n, out = base
                r = run_eval(str(CPU_CHECKPOINT), family, obs, n, (method,), out)
                rows.append(row(method, "–", r["methods"][method]["episodes"]))
            title = "fully observed (the scene's primitives)" if obs == "scene" else "from the depth camera"
            sections.append(f"### {family}, {title}\n\n{HEAD}\n" + "\n".join(rows))
    return sections


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", nargs="+", default=["rope", "dagger_rope"], choices=list(STAGES))
    ap.add_argument("--updates", type=int, default=300, help="policy updates per stage (DAgger's included)")
    ap.add_argument("--every", type=int, default=75, help="a checkpoint every K updates, each validated")
    ap.add_argument("--scenes", type=int, default=160)
    ap.add_argument("--problems-per-scene", type=int, default=4)
    ap.add_argument("--problems", type=int, default=100, help="test problems per family")
    ap.add_argument("--octomap-problems", type=int, default=50, help="per depth family")
    ap.add_argument("--validation-problems", type=int, default=100, help="per validation family")
    ap.add_argument("--work", type=Path, default=Path("outputs/bench_finetune_goal"))
    ap.add_argument("--section", default="finetune_goal", help="RESULTS.md section to write")
    args = ap.parse_args()
    work = args.work.resolve()
    stages = {"shipped": ("pretrained (shipped)", {0: CPU_CHECKPOINT}, {0: 0.0}, 0)}
    choice = [
        "| stage | families | updates | success % [95 %] | collision % (spheres) [95 %] | chosen |",
        "|---|---|---|---|---|---|",
    ]
    shown = set()
    for key in args.stages:
        stages[key], validation = run_stage(key, args, work)
        label, families = STAGES[key].label, STAGES[key].families
        for s, v in validation.items():
            if s == 0 and families in shown:
                continue  # the shipped checkpoint on these families has its row already
            shown.add(families)
            mark = "**yes**" if s == stages[key][3] else ""
            choice.append(
                f"| {label if s else 'pretrained (shipped)'} | {families.replace(',', ', ')} | {s} |"
                f" {_rate(v['episodes'], 'success')} | {_rate(v['episodes'], 'sphere_collision')} | {mark} |"
            )
    (work / "picks.json").write_text(
        json.dumps({k: [str(v[1][v[3]]), v[2][v[3]], v[3]] for k, v in stages.items()}, indent=1)
    )

    sections = test_tables(args, work, stages)
    labels = "; ".join(STAGES[k].label for k in args.stages)
    md = f"""## Fine-tuning the shipped checkpoint ({labels}) per family and type (issue "The network itself collides less")

Machine: {machine()}. Command: `python benchmarks/bench_finetune_goal.py --stages {" ".join(args.stages)} --updates
{args.updates} --every {args.every} --scenes {args.scenes} --problems {args.problems} --octomap-problems
{args.octomap_problems} --validation-problems {args.validation_problems} --section {args.section}`. Fine-tuning data:
{args.scenes * args.problems_per_scene} expert problems on {args.scenes} scenes (seed {DATA_SEED}) of the stage's families (tabletop and cubby unless
its label says four families): ROPE's and DAgger's rollout starts and the imitation part of every batch. Each stage: `python -m lerobot_avoid_everything.finetune
--policy.path=<shipped> --steps={args.updates} --batch_size=32 --save_freq={args.every}`, the learning rate held at 1e-4,
ROPE at the label's r from 128 rollouts at a time, DAgger with the conservative (2 cm) expert from 128 rollouts per round
(every state before a collision relabelled).{CAMERA_NOTE if "rope_camera" in args.stages else ""} Each stage's checkpoint is chosen on validation problems
(seed {VALIDATION_SEED}, {args.validation_problems} per family of the stage's data, fully observed): the fewest sphere collisions among
those at least as successful as the shipped checkpoint; where that is not the stage's last, the last is shown too. Test: the guard benchmark's problems (seed {TEST_SEED}, {args.problems}
per family, so its guarded figures stand beside these), the network alone, the 70-step protocol. Brackets: 95 %
Wilson intervals. Minutes: the stage's wall time up to that checkpoint on this machine's 2 cores (rollouts,
corrections, expert and updates).

### Choosing each stage's checkpoint (validation, the stage's families pooled)

{chr(10).join(choice)}

{(chr(10) * 2).join(sections)}
"""
    write_section(args.section, md)
    print(md)


if __name__ == "__main__":
    main()
