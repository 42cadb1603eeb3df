"""WiSE-FT between the shipped checkpoint and a fine-tuning of it (issue "The network itself collides less"): does a
mix of the two keep the fine-tuning's cubby gains and the shipped checkpoint's dresser?

RESULTS "ship_check": the progress stage of "finetune_progress_long" cuts cubby collisions and doubles its gain from
depth, but loses dresser success, a family outside its data. Weight-space interpolation toward the network it
started from (`finetune.interpolate`; Wortsman et al., CVPR 2022) is the known remedy for what fine-tuning forgets.

`python benchmarks/bench_finetune_interpolate.py` fine-tunes `--stage` (a stage of `bench_finetune_goal`, on its data,
with its flags) for `--updates`, mixes its last checkpoint with the shipped one at each of `--alphas`, and runs every
mix and both ends on validation problems (seed 34000, `--validation-problems` per family, fully observed, the network
alone) of all four families: the loss to undo is on a family the stage's own validation does not hold. The pick is
`bench_finetune_goal`'s rule (fewest pooled sphere collisions among those at least as successful as the shipped
checkpoint; the smaller alpha on a tie). With `--base-stage`, the mixes run between that stage's fine-tuning
(alpha = 0) and `--stage`'s, a soup of two fine-tunings of the shipped checkpoint, which stays the success floor and
a reference row. The pick's test figures come from `bench_ship_check.py --candidate` (paired with
the shipped checkpoint, the test problems and 300 more per family), whose command the section gives. Everything lands
under `outputs/bench_finetune_interpolate/` (a rerun reuses what is finished) and in RESULTS.md, section
`--section`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import machine, write_section  # noqa: E402
from bench_finetune import finetune  # noqa: E402
from bench_finetune_goal import COMMON, DATA_SEED, FAMILIES, STAGES, VALIDATION_SEED, choose, data, pooled  # noqa: E402
from bench_guard import _rate  # noqa: E402
from bench_guard import evaluate as run_eval  # noqa: E402

from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT  # noqa: E402
from lerobot_avoid_everything.finetune.interpolate import interpolate_checkpoint  # noqa: E402


def validate(ckpt: Path, out: Path, n: int) -> dict[str, dict]:
    """The checkpoint on `n` validation problems of each family, and pooled ("all")."""
    per = {
        f: run_eval(str(ckpt), f, "scene", n, ("policy",), out / f"{f}_validation", VALIDATION_SEED) for f in FAMILIES
    }
    return {**{f: pooled([r]) for f, r in per.items()}, "all": pooled(list(per.values()))}


def tune(key: str, updates: int, args, work: Path) -> tuple[Path, str]:
    """Stage `key` fine-tuned from the shipped checkpoint for `updates` on its data (reused when finished): its last
    checkpoint, and its command with the wall time it took, for the section."""
    stage = STAGES[key]
    dataset = data(work, args.scenes, args.problems_per_scene, stage.families, stage.goal_rule)
    flags = [*COMMON, *stage.flags, f"--steps={updates}", f"--save_freq={args.every}"]
    print(f"fine-tuning: {stage.label}", flush=True)
    tuned, seconds, _ = finetune(CPU_CHECKPOINT, dataset, work / key, flags)
    command = f"`python -m lerobot_avoid_everything.finetune --policy.path=<shipped> {' '.join(flags)}`"
    return tuned, f"{command} ({seconds / 60:.0f} min here)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default="rope_nearest_progress", choices=list(STAGES))
    ap.add_argument("--updates", type=int, default=450, help="the stage's policy updates")
    ap.add_argument(
        "--base-stage",
        choices=list(STAGES),
        help="mix with this stage's fine-tuning instead of the shipped checkpoint: a soup of two fine-tunings of it",
    )
    ap.add_argument("--base-updates", type=int, default=450, help="the base stage's policy updates")
    ap.add_argument("--every", type=int, default=150, help="a checkpoint every K updates (as finetune_progress_long)")
    ap.add_argument("--alphas", type=float, nargs="+", default=[0.25, 0.5, 0.75], help="weights of the fine-tuning")
    ap.add_argument("--scenes", type=int, default=160)
    ap.add_argument("--problems-per-scene", type=int, default=4)
    ap.add_argument("--validation-problems", type=int, default=100, help="per family")
    ap.add_argument("--work", type=Path, default=Path("outputs/bench_finetune_interpolate"))
    ap.add_argument("--section", default="finetune_interpolate", help="RESULTS.md section to write")
    args = ap.parse_args()
    work = args.work.resolve()
    stage = STAGES[args.stage]
    if args.base_stage == args.stage:
        ap.error("--base-stage must differ from --stage")

    tuned, stage_cmd = tune(args.stage, args.updates, args, work)
    base, base_name = CPU_CHECKPOINT, "shipped"
    if args.base_stage:
        base, base_cmd = tune(args.base_stage, args.base_updates, args, work)
        base_name = args.base_stage
    name = args.stage if base_name == "shipped" else f"{base_name}+{args.stage}"
    checkpoints = {0.0: base, 1.0: tuned}
    for alpha in sorted(set(args.alphas) - {0.0, 1.0}):
        out = work / "mixes" / f"{name}_{alpha:g}"
        checkpoints[alpha] = (
            out if (out / "model.safetensors").exists() else interpolate_checkpoint(base, tuned, alpha, out)
        )
    checkpoints = dict(sorted(checkpoints.items()))
    # Each end's validation is the one its own stage's mixes ran (`<stage>_1`), so a soup reruns neither.
    eval_dir = {0.0: "shipped" if base_name == "shipped" else f"{base_name}_1", 1.0: f"{args.stage}_1"}
    validation = {
        a: validate(c, work / "eval" / eval_dir.get(a, f"{name}_{a:g}"), args.validation_problems)
        for a, c in checkpoints.items()
    }
    shipped = (
        validation[0.0]
        if base_name == "shipped"
        else validate(CPU_CHECKPOINT, work / "eval" / "shipped", args.validation_problems)
    )
    chosen = choose({a: v["all"] for a, v in validation.items()}, floor=shipped["all"]["success_pct"])
    pick = {"alpha": chosen, "checkpoint": None if chosen is None else str(checkpoints[chosen])}
    (work / f"pick_{name}.json").write_text(json.dumps(pick, indent=1))

    ends = {0.0: "0 (shipped)", 1.0: f"1 ({args.updates} updates)"}
    if base_name != "shipped":
        ends[0.0] = f"0 ({STAGES[base_name].label}, {args.base_updates} updates)"
    head = ["alpha (weight of the fine-tuning)"]
    head += [f"{f} {m} %" for f in FAMILIES for m in ("success", "collisions")]
    head += ["all success % [95 %]", "all collisions % [95 %]", "chosen"]
    rows = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    listed = {**({"shipped (reference)": shipped} if base_name != "shipped" else {}), **validation}
    for a, v in listed.items():
        cells = [a if isinstance(a, str) else ends.get(a, f"{a:g}")]
        for f in FAMILIES:
            cells += [f"{v[f]['success_pct']:.0f}", f"{v[f]['collision_pct']:.0f}"]
        cells += [_rate(v["all"]["episodes"], "success"), _rate(v["all"]["episodes"], "sphere_collision")]
        cells.append("**yes**" if a == chosen else "")
        rows.append("| " + " | ".join(cells) + " |")
    if base_name == "shipped":
        label = f"{stage.label}, {args.updates} updates, mixed at alpha = {chosen}"
        what = "the shipped checkpoint and a fine-tuning of it"
        mixed = f'The stage: "{stage.label}" (`bench_finetune_goal`), {stage_cmd}.'
        formula = "every weight (1 - A) x shipped + A x fine-tuned"
        command = f"--stage {args.stage} --updates {args.updates}"
    else:
        base_label = STAGES[base_name].label
        label = f"soup of {base_label} ({args.base_updates} updates) and {stage.label} ({args.updates} updates) at alpha = {chosen}"
        what = "two fine-tunings of the shipped checkpoint, mixed in weight space (a soup)"
        mixed = (
            f'The base: "{base_label}", {base_cmd}. The fine-tuning: "{stage.label}", {stage_cmd}. Both start from the'
            " shipped checkpoint (stages of `bench_finetune_goal`)."
        )
        formula = "every weight (1 - A) x base + A x fine-tuning"
        command = (
            f"--base-stage {base_name} --base-updates {args.base_updates} --stage {args.stage} --updates {args.updates}"
        )
    # Pairing a mix the validation passed over would choose it on the test problems.
    if chosen is None:
        test = "No mix is as successful as the shipped checkpoint, so there is no candidate to pair."
    elif base_name == "shipped" and chosen == 0.0:
        test = "The pick is the shipped checkpoint itself, so there is no candidate to pair."
    else:
        test = f"Its test figures: `python benchmarks/bench_ship_check.py --candidate '{label}=<mix>'`."
    md = f"""## WiSE-FT: {what} (issue "The network itself collides less")

Machine: {machine()}. Command: `python benchmarks/bench_finetune_interpolate.py {command} --scenes {args.scenes} --every {args.every} --alphas
{" ".join(f"{a:g}" for a in args.alphas)} --validation-problems {args.validation_problems} --section {args.section}`.
Data: {args.scenes * args.problems_per_scene} expert problems on {args.scenes} scenes (seed {DATA_SEED}) of
{stage.families.replace(",", ", ")}. {mixed} Each mix: `python -m lerobot_avoid_everything.finetune.interpolate
<base> <fine-tuning> --alpha A`, {formula}. Validation: seed {VALIDATION_SEED}, {args.validation_problems} problems
per family of all four families, fully observed, the network alone, the 70-step protocol; success and
sphere-collision rates in %, the pooled ones with 95 % Wilson intervals. Pick: the fewest pooled collisions among the
mixes at least as successful as the shipped checkpoint. {test}

{chr(10).join(rows)}
"""
    write_section(args.section, md)
    print(md)
    print(f"pick: alpha = {chosen}, {pick['checkpoint']}")


if __name__ == "__main__":
    main()
