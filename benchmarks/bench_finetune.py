"""ROPE and DAgger from the shipped CPU checkpoint: collisions, success and reaching before and after (cf. Figure 3).

`python benchmarks/bench_finetune.py` rewrites the `finetune` section of benchmarks/RESULTS.md and writes
`benchmarks/finetune_figure.png`. It generates a cubby dataset with the expert (the fine-tuning's dataset
states and, for DAgger, its mix), fine-tunes copies of the shipped checkpoint
(`lerobot_avoid_everything/checkpoints/cpu_tabletop_cubby`) with `python -m lerobot_avoid_everything.finetune`
(ROPE at r = 0, 0.2, 0.5; DAgger with the 5 mm and the 2 cm expert; 2 cm DAgger then ROPE), and evaluates every
checkpoint with the evaluation runner on the same fresh cubby problems, fully observed and from the depth camera.
`--queries N` instead tallies DAgger's expert queries from N rollouts (section `dagger_queries`).
`--long N` instead fine-tunes with ROPE for N updates at a held learning rate of 1e-4 (`--long-ratios`), evaluates
the checkpoints every N/3 updates (`--long-every`), chooses the one to report on other fresh problems, and rewrites
the section `finetune_long_<scenes>_scenes`; `--long-from M` extends the finished M-update run instead.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine, write_section  # noqa: E402
from bench_eval import dataset  # noqa: E402
from bench_shipped import wilson  # noqa: E402
from lerobot.common.train_utils import get_step_checkpoint_dir  # noqa: E402

from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT  # noqa: E402
from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate  # noqa: E402
from lerobot_avoid_everything.finetune.dagger import EXPERTS  # noqa: E402

HERE = Path(__file__).resolve().parent
EVAL_SEED = 90000  # the shipped section's problems: never in any training data
VALIDATION_SEED = 91000  # other fresh problems, on which a long run's checkpoint is chosen (never reported as test)
FIGURE_DATA = HERE / "finetune_figure.json"  # what the figure shows, kept so that each mode redraws its part


def held_lr(lr: str) -> list[str]:
    """Flags that hold the learning rate at `lr` (no warm-up, no decay)."""
    return [f"--policy.{k}={lr}" for k in ("optimizer_lr", "optimizer_warmup_start_lr", "optimizer_final_lr")]


LOW_LR = held_lr("1e-5")


def run_once(cmd: list[str], done: Path, what: str) -> float:
    """Run `cmd` offline (no Hub, MuJoCo on EGL) unless `done` records a finished run of `what`; its wall seconds.
    A finished run of something else there (another `--updates` into the same work folder) is refused."""
    if done.exists():
        ran = json.loads(done.read_text()).get("what", what)  # runs recorded before `what` was have none
        if ran != what:
            raise SystemExit(f"{done.parent} holds a finished run of {ran}, not {what}: pass another --work")
    else:
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "MUJOCO_GL": "egl"}
        t0 = time.perf_counter()
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode:
            raise RuntimeError(f"{what} failed ({r.returncode}):\n{r.stderr[-3000:]}")
        done.write_text(json.dumps({"seconds": time.perf_counter() - t0, "what": what}))
    return json.loads(done.read_text())["seconds"]


def finetune(
    pretrained: Path, data: tuple[Path, str], out: Path, args: list[str], resume: bool = False
) -> tuple[Path, float, float]:
    """Fine-tune a copy; returns the checkpoint, the wall seconds and the expert's share of the DAgger wall time
    (0 without DAgger). A finished run in `out` is reused. With `resume`, `pretrained` is a checkpoint of the run in
    `out`, which goes on from it (LeRobot's `--resume`: its optimizer, schedule and step count)."""
    root, repo_id = data
    start = (
        [f"--config_path={pretrained / 'train_config.json'}", "--resume=true"]
        if resume
        else [f"--policy.path={pretrained}"]
    )
    cmd = [
        sys.executable,
        "-m",
        "lerobot_avoid_everything.finetune",
        *start,
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--output_dir={out}",
        "--policy.device=cpu",
        "--wandb.enable=false",
        "--policy.push_to_hub=false",
        *args,
    ]
    seconds = run_once(cmd, out / "bench_done.json", f"fine-tuning ({' '.join(args)})")
    state = json.loads((out / "finetune_state.json").read_text())
    return out / "checkpoints" / "last" / "pretrained_model", seconds, float(state.get("expert_time_share", 0.0))


def _dagger_log(out: Path) -> dict:
    """Queries and answers of the DAgger rounds of a run (its log lines of phase "dagger"), summed."""
    log = out / "finetune_log.json"
    totals = {"expert_queries": 0, "relabelled_episodes": 0, "answered_from_inside_margin": 0}
    if log.exists():
        for e in json.loads(log.read_text()):
            if e.get("phase") == "dagger":
                for k in totals:
                    totals[k] += int(e.get(k, 0))
    return totals


def _evaluate(ckpt: Path, obs_type: str, n: int, out: Path, seed: int = EVAL_SEED) -> dict:
    s = EvalSettings(
        methods=("policy",),
        policy_path=str(ckpt),
        family="cubby",
        num_problems=n,
        seed=seed,
        obs_type=obs_type,
        render_episodes=0,
        output_dir=str(out),
    )
    return evaluate(s, progress=lambda m: None)["methods"]["policy"]


def _rate(episodes: list[dict], key: str) -> str:
    k, n = sum(bool(e[key]) for e in episodes), len(episodes)
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} [{lo:.1f}, {hi:.1f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=CPU_CHECKPOINT, help="the pretrained checkpoint")
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--problems-per-scene", type=int, default=4)
    ap.add_argument("--finetune-steps", type=int, default=60)
    ap.add_argument("--eval-problems", type=int, default=200)
    ap.add_argument(
        "--work", type=Path, default=Path("outputs/bench_finetune"), help="runs land here; a rerun reuses them"
    )
    ap.add_argument(
        "--long",
        type=int,
        default=0,
        metavar="N",
        help="instead of the table: ROPE held at lr 1e-4 for N updates, evaluated every N/3 (section finetune_long_<scenes>_scenes)",
    )
    ap.add_argument("--long-ratios", nargs="+", default=["0.5"], help="ROPE's r for --long")
    ap.add_argument("--long-every", type=int, default=0, metavar="K", help="--long: evaluate every K updates")
    ap.add_argument(
        "--long-from",
        type=int,
        default=0,
        metavar="M",
        help="--long: go on from the finished M-update run in --work (resumed, its updates counted) instead of"
        " starting over",
    )
    ap.add_argument(
        "--queries",
        type=int,
        default=0,
        metavar="N",
        help="instead of the table: DAgger's expert queries from N rollouts of the shipped checkpoint, each expert's"
        " answers (section dagger_queries)",
    )
    args = ap.parse_args()
    work = args.work.resolve()
    data = (work / "cubby", "local/bench_eval_cubby")
    if not (data[0] / "meta" / "info.json").exists():
        dataset(data[0], args.scenes, args.problems_per_scene, seed=11)
    if args.long:
        return long_runs(args, work, data)
    if args.queries:
        return query_table(args, data)
    steps = args.finetune_steps
    common = [f"--steps={steps}", "--batch_size=32", f"--save_freq={steps}"]
    rope = ["--rope.rollout_batch_size=128"]
    dagger = ["--dagger.rollouts_per_round=64", f"--dagger.steps_per_round={steps}", "--dagger.workers=2"]
    recipes = {
        "ROPE r = 0.0": ["--method=rope", "--rope.ratio=0.0", *rope],
        "ROPE r = 0.2": ["--method=rope", "--rope.ratio=0.2", *rope],
        "ROPE r = 0.5": ["--method=rope", "--rope.ratio=0.5", *rope],
        "DAgger, 5 mm expert": ["--method=dagger", "--dagger.expert=default", *dagger],
        "DAgger, 2 cm expert": ["--method=dagger", "--dagger.expert=conservative", *dagger],
        # Twice the updates: the DAgger round's, then as many of ROPE (r = 0.2).
        "DAgger 2 cm, then ROPE r = 0.2": [
            "--method=dagger_rope",
            "--dagger.expert=conservative",
            *dagger,
            "--rope.ratio=0.2",
            *rope,
            f"--steps={2 * steps}",
        ],
        # The shipped run ended at its final learning rate, 1e-5; the recipes above restart the preset's schedule
        # (warm-up from 1e-4 toward 1e-3). These two hold 1e-5 instead.
        "ROPE r = 0.2, lr 1e-5": ["--method=rope", "--rope.ratio=0.2", *rope, *LOW_LR],
        "DAgger, 2 cm expert, lr 1e-5": ["--method=dagger", "--dagger.expert=conservative", *dagger, *LOW_LR],
    }
    runs = {"pretrained (shipped)": (args.checkpoint, 0.0, 0.0, None)}
    for i, (name, extra) in enumerate(recipes.items()):
        out = work / f"run_{i}"
        print(f"fine-tuning: {name}", flush=True)
        runs[name] = (*finetune(args.checkpoint, data, out, [*common, *extra]), out)
    rows = {"scene": [], "depth": []}
    points, queries = [], []
    for i, (name, (ckpt, seconds, expert_share, out)) in enumerate(runs.items()):
        for obs in rows:
            result = _evaluated(ckpt, obs, args.eval_problems, work / "eval" / f"{i}_{obs}", name)
            m, eps = result["summary"], result["episodes"]
            rows[obs].append(
                f"| {name} | {_rate(eps, 'success')} | {m['reached_pct']:.1f} | {_rate(eps, 'sphere_collision')} |"
                f" {m['mesh_collision_pct']:.1f} | {m['position_error_cm']:.2f} | {m['orientation_error_deg']:.1f} |"
                f" {seconds / 60:.1f} | {100 * expert_share:.0f} % |"
            )
            if obs == "scene":
                points.append((name, m["sphere_collision_pct"], m["success_pct"]))
        if out is not None and "DAgger" in name:
            q = _dagger_log(out)
            queries.append(
                f"| {name} | {q['expert_queries']} | {q['relabelled_episodes']} | {q['answered_from_inside_margin']} |"
            )
    _figure(recipes=points)
    header = (
        "| checkpoint | success % [95 %] | reached % | collision % spheres [95 %] | collision % meshes |"
        " position error cm | orientation error ° | fine-tune minutes | expert share of wall time |\n"
        "|---|---|---|---|---|---|---|---|---|"
    )
    md = f"""## Fine-tuning: ROPE and DAgger from the shipped CPU checkpoint

Machine: {machine()}. Command: `python benchmarks/bench_finetune.py --scenes {args.scenes} --problems-per-scene
{args.problems_per_scene} --finetune-steps {args.finetune_steps} --eval-problems {args.eval_problems}`.
Pretrained: the shipped CPU checkpoint (`lerobot_avoid_everything/checkpoints/cpu_tabletop_cubby`). Fine-tuning
data: {args.scenes * args.problems_per_scene} expert cubby problems ({args.scenes} scenes, seed 11): ROPE's rollout starts, DAgger's rollout starts
and mix. Each recipe: `python -m lerobot_avoid_everything.finetune --policy.path=<shipped> --steps={steps}
--batch_size=32` with `--method=rope --rope.ratio=R --rope.rollout_batch_size=128`, or `--method=dagger
--dagger.expert=default|conservative --dagger.rollouts_per_round=64 --dagger.steps_per_round={steps}` (one round; every
state before each collision relabelled), or both (`--method=dagger_rope`, {2 * steps} updates). Learning rate: the
checkpoint's preset schedule restarts (warm-up from 1e-4 toward 1e-3), except in the rows marked "lr 1e-5", which add
`--policy.optimizer_lr=1e-5 --policy.optimizer_warmup_start_lr=1e-5 --policy.optimizer_final_lr=1e-5` (the shipped
run's final rate, held). Evaluation: the runner
on the same {args.eval_problems} fresh cubby problems (seed {EVAL_SEED}, as "shipped"), 70 steps; brackets: 95 % Wilson
intervals. Paper anchor (third-party re-run of the official checkpoints, cubby): collisions 7.30 % → 0.84 %.
Figure: `benchmarks/finetune_figure.png`.

### Fully observed (scene primitives)

{header}
{chr(10).join(rows["scene"])}

### From the depth camera

{header}
{chr(10).join(rows["depth"])}

### DAgger's expert queries (one per state before a collision)

| recipe | queries | answered (relabelled episodes) | answered from a start inside the margin |
|---|---|---|---|
{chr(10).join(queries)}
"""
    write_section("finetune", md)
    print(md)


def _evaluated(ckpt: Path, obs: str, n: int, ev_dir: Path, label: str, seed: int = EVAL_SEED) -> dict:
    """The runner's result for a checkpoint, cached in `ev_dir`."""
    cache = ev_dir / "bench_summary.json"
    if cache.exists():
        return json.loads(cache.read_text())
    print(f"evaluating: {label}, {obs}, seed {seed}", flush=True)
    result = _evaluate(ckpt, obs, n, ev_dir, seed)
    cache.write_text(json.dumps(result))
    return result


def _extended(shorter: Path, out: Path, data: tuple[Path, str], flags: list[str]) -> tuple[float, float]:
    """A finished shorter run copied to `out` and resumed from its last checkpoint for the updates in `flags`;
    returns the wall seconds of each part."""
    before = json.loads((shorter / "bench_done.json").read_text())["seconds"]
    if not out.exists():
        shutil.copytree(shorter, out, symlinks=True)
        (out / "bench_done.json").unlink()
    last = (shorter / "checkpoints" / "last").resolve().name
    _, seconds, _ = finetune(out / "checkpoints" / last / "pretrained_model", data, out, flags, resume=True)
    return before, seconds


def _run_parts(args, work: Path, data: tuple[Path, str], r: str, out: Path, flags: list[str]) -> list:
    """The long run in `out` (started, or extended from the `--long-from` run): `[(updates, wall seconds)]` of
    each part."""
    n = args.long
    if not args.long_from:
        return [(n, finetune(args.checkpoint, data, out, flags)[1])]
    before, after = _extended(work / f"long_r{r}_{args.long_from}", out, data, flags)
    return [(args.long_from, before), (n - args.long_from, after)]


def _minutes(parts: list, step: int) -> float:
    """Wall minutes of the run up to `step`, pro rata within each part."""
    done, total = 0, 0.0
    for updates, seconds in parts:
        total += seconds * min(1.0, max(0, step - done) / updates)
        done += updates
    return total / 60


def _chosen(summaries: dict[int, dict]) -> int:
    """The updates of the checkpoint to report: the fewest sphere collisions on the validation problems among
    those at least as successful there as the pretrained one (step 0), fewer updates on a tie."""
    floor = summaries[0]["success_pct"]
    eligible = [step for step, m in summaries.items() if m["success_pct"] >= floor]
    return min(eligible, key=lambda step: (summaries[step]["sphere_collision_pct"], step))


def long_runs(args, work: Path, data: tuple[Path, str]) -> None:
    """ROPE for `args.long` updates at a held 1e-4 (r from `args.long_ratios`), its checkpoints along the way
    evaluated fully observed, one chosen on the validation problems, and that one and the last also from depth;
    the shipped checkpoint beside them."""
    n = args.long
    every = args.long_every or max(1, n // 3)
    common = [f"--steps={n}", "--batch_size=32", f"--save_freq={every}", "--rope.rollout_batch_size=128"]
    header = (
        "| checkpoint | updates | success % [95 %] | reached % | collision % spheres [95 %] | collision % meshes |"
        " position error cm | orientation error ° | fine-tune minutes |\n|---|---|---|---|---|---|---|---|---|"
    )
    rows = {"scene": [], "depth": []}

    def row(obs: str, label: str, updates: int, result: dict, minutes: float) -> None:
        m, eps = result["summary"], result["episodes"]
        rows[obs].append(
            f"| {label} | {updates} | {_rate(eps, 'success')} | {m['reached_pct']:.1f} |"
            f" {_rate(eps, 'sphere_collision')} | {m['mesh_collision_pct']:.1f} | {m['position_error_cm']:.2f} |"
            f" {m['orientation_error_deg']:.1f} | {minutes:.1f} |"
        )

    for obs in rows:
        row(
            obs,
            "pretrained (shipped)",
            0,
            _evaluated(
                args.checkpoint, obs, args.eval_problems, work / "eval_long" / f"pretrained_{obs}", "pretrained"
            ),
            0.0,
        )
    picks = []
    for r in args.long_ratios:
        name, out = f"ROPE r = {r}, lr 1e-4", work / f"long_r{r}_{n}"
        print(f"fine-tuning: {name}, {n} updates", flush=True)
        flags = [*common, "--method=rope", f"--rope.ratio={r}", *held_lr("1e-4")]
        curve = []
        parts = _run_parts(args, work, data, r, out, flags)

        steps = {0: args.checkpoint}
        for step in range(every, n + 1, every):
            steps[step] = get_step_checkpoint_dir(out, n, step) / "pretrained_model"

        def ev_dir(step: int, what: str, out: Path = out, shorter: str = f"long_r{r}_{args.long_from}") -> Path:
            # The shorter run's checkpoints are the same files: their evaluations are reused.
            run = "pretrained" if step == 0 else shorter if step <= args.long_from else out.name
            return work / "eval_long" / (f"{run}_{what}" if step == 0 else f"{run}_{step}_{what}")

        validation = {
            step: _evaluated(ckpt, "scene", args.eval_problems, ev_dir(step, "validation"), name, VALIDATION_SEED)
            for step, ckpt in steps.items()
        }
        chosen = _chosen({step: v["summary"] for step, v in validation.items()})
        picks.append((name, chosen, validation))
        for step, ckpt in list(steps.items())[1:]:
            for obs in ("scene", "depth") if step in (n, args.long_from, chosen) else ("scene",):
                ev = _evaluated(ckpt, obs, args.eval_problems, ev_dir(step, obs), name)
                row(obs, name + (" (chosen)" if step == chosen else ""), step, ev, _minutes(parts, step))
                if obs == "scene":
                    m = ev["summary"]
                    curve.append((step, m["sphere_collision_pct"], m["success_pct"]))
        _figure(long=(f"{name}, rollouts from {args.scenes} scenes", curve))
    selection = [
        f"| {name if step else 'pretrained (shipped)'} | {step} | {_rate(v['episodes'], 'success')} |"
        f" {_rate(v['episodes'], 'sphere_collision')} |"
        f" {'**yes**' if step == chosen else ''} |"
        for name, chosen, validation in picks
        for step, v in validation.items()
    ]
    extra = (f" --long-every {args.long_every}" if args.long_every else "") + (
        f" --long-from {args.long_from}" if args.long_from else ""
    )
    resumed = (
        f"\nThe first {args.long_from} updates are the finished {args.long_from}-update run's, resumed from its last"
        " checkpoint (`--resume=true`: optimizer state, schedule and step count; ROPE's rollouts start afresh)."
        if args.long_from
        else ""
    )
    md = f"""## Fine-tuning for longer: ROPE held at lr 1e-4, rollouts from {args.scenes} scenes

Machine: {machine()}. Command: `python benchmarks/bench_finetune.py --long {n} --long-ratios {" ".join(args.long_ratios)}
--scenes {args.scenes} --problems-per-scene {args.problems_per_scene} --eval-problems {args.eval_problems}{extra}`.{resumed}
The shipped CPU checkpoint fine-tuned with `python -m lerobot_avoid_everything.finetune --method=rope
--rope.ratio=R --rope.rollout_batch_size=128 --steps={n} --batch_size=32` and the learning rate held at 1e-4
(`--policy.optimizer_lr=1e-4 --policy.optimizer_warmup_start_lr=1e-4 --policy.optimizer_final_lr=1e-4`), from
{args.scenes * args.problems_per_scene} expert cubby problems ({args.scenes} scenes, seed 11; ROPE's rollout starts). Its
checkpoints every {every} updates are evaluated on the same {args.eval_problems} fresh cubby problems (seed {EVAL_SEED}),
the last also from depth. Minutes: the run's wall time up to that checkpoint (pro rata). Brackets: 95 % Wilson intervals.
The checkpoint to report ("chosen", also from depth) is picked on {args.eval_problems} other fresh cubby problems (seed
{VALIDATION_SEED}), never on the problems below: the fewest sphere collisions among the checkpoints at least as
successful there as the pretrained one.

### Choosing the checkpoint: validation problems (seed {VALIDATION_SEED}, fully observed)

| run | updates | success % [95 %] | collision % spheres [95 %] | chosen |
|---|---|---|---|---|
{chr(10).join(selection)}

### Fully observed (scene primitives)

{header}
{chr(10).join(rows["scene"])}

### From the depth camera

{header}
{chr(10).join(rows["depth"])}
"""
    write_section(f"finetune_long_{args.scenes}_scenes", md)
    print(md)


def query_table(args, data: tuple[Path, str]) -> None:
    """The expert queries of one DAgger round from the shipped checkpoint's rollouts (every state before each
    collision), answered by the 5 mm and the 2 cm expert: outcomes, starts inside the margin, goals inside it."""
    from collections import Counter

    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.finetune.dagger import DaggerConfig, relabel_jobs, run_expert, states_of
    from lerobot_avoid_everything.policy.loading import load_policy

    root, repo_id = data
    dataset = LeRobotDataset(repo_id, root=root)
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=args.queries, shuffle=True, generator=torch.Generator().manual_seed(0)
    )
    batch = states_of(next(iter(loader)))
    policy, _, _ = load_policy(str(args.checkpoint))
    rows = []
    for expert in ("default", "conservative"):
        cfg = DaggerConfig(expert=expert, rollouts_per_round=args.queries)
        with torch.no_grad():
            jobs, stats = relabel_jobs(policy, batch, cfg, seed=0)
        t0 = time.perf_counter()
        results, expert_s = run_expert(jobs, 2)
        wall = time.perf_counter() - t0
        answered = [r for r in results if r[0] is not None]
        refusals = Counter(r[1] for r in results if r[0] is None)
        rows.append(
            f"| {expert} ({int(1000 * EXPERTS[expert])} mm) | {stats['rollouts']} | {stats['collided']} | {len(jobs)} |"
            f" {len(answered)} ({100 * len(answered) / max(len(jobs), 1):.0f} %) | {sum(r[3] for r in answered)} |"
            f" {sum(r[4] for r in answered)} | {', '.join(f'{k} {v}' for k, v in refusals.most_common()) or '–'} |"
            f" {expert_s / max(len(jobs), 1):.2f} | {wall / 60:.1f} |"
        )
    md = f"""## DAgger's expert queries from the shipped checkpoint

Machine: {machine()}. Command: `python benchmarks/bench_finetune.py --queries {args.queries}`.
{args.queries} states of the fine-tuning data above (seed 0), rolled out by the shipped checkpoint for 50 steps;
every state before each collision is a query (`finetune.dagger.relabel_jobs`), answered in 2 worker processes.
Inside the margin: answered queries whose start lay inside the expert's margin (moved out of it first). Into the
margin: answered queries whose every goal lay inside it (the target's IK solutions all nearer an obstacle than the
margin; before the goal-side approach these were refused as `no_collision_free_ik`).

| expert | rollouts | collided | queries | answered | from inside the margin | into the margin | refused | expert s / query | wall minutes |
|---|---|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}
"""
    write_section("dagger_queries", md)
    print(md)


def _figure(recipes: list | None = None, long: tuple[str, list] | None = None) -> None:
    """Redraw `finetune_figure.png` from `finetune_figure.json`, first replacing its recipe points
    `[(name, collision %, success %)]` (the table) or one long run's curve `(label, [(updates, collision %,
    success %)])`: each mode of the benchmark updates its own part and the figure shows both."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = json.loads(FIGURE_DATA.read_text()) if FIGURE_DATA.exists() else {"recipes": [], "long": {}}
    if recipes is not None:
        data["recipes"] = [list(p) for p in recipes]
    if long is not None:
        data["long"][long[0]] = [list(p) for p in long[1]]
    FIGURE_DATA.write_text(json.dumps(data, indent=1) + "\n")

    fig, ax = plt.subplots(figsize=(9, 6))
    points = data["recipes"]
    placed: list[tuple[float, float]] = []
    for k, (name, coll, success) in enumerate(points):
        ax.scatter(coll, success, s=120 if k == 0 else 40, marker="*" if k == 0 else "o", color=f"C{k + 2}", zorder=3)
        # A label moves down past the labels already placed nearby (in data units: ~0.7 success points per line):
        # recipes that barely move the checkpoint land on it or next to each other.
        y = success + 0.3
        while any(abs(coll - px) < 6 and abs(y - py) < 0.7 for px, py in placed):
            y -= 0.7
        placed.append((coll, y))
        ax.annotate(name, (coll, success), xytext=(coll + 0.5, y), fontsize=8)
    for label, curve in data["long"].items():
        # From the shipped checkpoint (the table's first point), through each evaluated checkpoint.
        start = [(0, *points[0][1:])] if points else []
        u, c, s = zip(*(start + curve), strict=True)
        (line,) = ax.plot(c, s, "-", marker=".", alpha=0.6, label=label)
        for x, y, updates in zip(c[1:], s[1:], u[1:], strict=True):
            ax.annotate(
                str(updates), (x, y), textcoords="offset points", xytext=(-8, 5), fontsize=7, color=line.get_color()
            )
    if points:
        ax.axvline(points[0][1] / 2, color="grey", linestyle=":", label="half the shipped collision rate (goal)")
    ax.legend(fontsize=8, loc="lower left", title="curves: updates at each checkpoint", title_fontsize=8)
    ax.set(
        xlabel="collision rate %, sphere model",
        ylabel="success %",
        title="Fine-tuning the shipped CPU checkpoint: the recipes at 60 updates, ROPE r = 0.5 for longer\n"
        "(cubby, the same 200 fresh problems, fully observed)",
    )
    fig.tight_layout()
    fig.savefig(HERE / "finetune_figure.png", dpi=100)


if __name__ == "__main__":
    main()
