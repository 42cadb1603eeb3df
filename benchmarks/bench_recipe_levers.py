"""Where the recipe's time goes (issue "The network itself collides less", item 2): which lever of the imitation
recipe buys the most, per hour of this machine, on the same test problems.

`python benchmarks/bench_recipe_levers.py` continues the shipped checkpoint with `lerobot-train --policy.path`
(behaviour cloning and the collision loss, the rate held, the same batch and steps for every imitation lever but
the 4x one) on fresh expert data (seed 0, the shipped run's, the same number of scenes for every data mix):
- the shipped mix (tabletop and cubby): the control;
- cubby alone: twice the cubby samples;
- all four families: merged cubby and dresser scenes, which the shipped run never saw;
- the shipped mix with a heavier collision loss (`--policy.collision_loss_weight`);
- the shipped mix for 4x the steps: what the pretraining curve points to, more of the same;
- beside them, "finetune_goal"'s ROPE stage (`--rope-updates` updates, its own data: tabletop and cubby, or all
  four families), which trains on the network's own states;
- the shipped mix from a data expert with a wider margin (1 cm, 2 cm: `margin_*`), or planned to the nearest
  admissible goal (`task.GOAL_RULES["nearest"]`, the shipped run's rule) instead of the default least-blocked one
  (`nearest_*`, and ROPE on such data, `rope_nearest`); with these, the section also gives each mix's closest
  pass and detour, per problem type.
Each run and the shipped checkpoint are evaluated, the network alone, fully observed (and the `--depth-levers`
from the depth camera, tabletop and cubby), on the guard benchmark's test problems (seed 33000, 100 per family,
all four families), per type; the table gives each lever's change
against the shipped checkpoint per hour of training on this machine's 2 cores. A wider CPU preset is not a
lever here: it starts from scratch (the shipped recipe, ~1 h 45 min on 2 cores with its data), not from the
shipped weights.
Everything lands under `--work` (`outputs/bench_recipe_levers/`; a rerun reuses what is finished, so another
`--scenes` needs another `--work`) and in RESULTS.md, section `--section` ("recipe_levers").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import machine, write_section  # noqa: E402
from bench_camera_clouds import DATA_SEED, data, head, row, shipped_evals, train  # noqa: E402
from bench_finetune_goal import DEPTH_FAMILIES  # noqa: E402
from bench_guard import FAMILIES  # noqa: E402
from bench_guard import SEED as TEST_SEED  # noqa: E402
from bench_guard import evaluate as run_eval  # noqa: E402

from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT  # noqa: E402

# name: (families, the data expert's `ExpertConfig` fields other than the default's, the goal rule it plans to)
MIXES = {
    "shipped_mix": ("tabletop,cubby", {}, "least_blocked"),
    "cubby": ("cubby", {}, "least_blocked"),
    "four_families": (",".join(FAMILIES), {}, "least_blocked"),
    # "collision_anatomy": the network's collisions are its hand grazing an opening by millimetres, where the
    # default expert passes 5 mm from it; demonstrations that keep more teach the margin the network lacks.
    "shipped_mix_1cm": ("tabletop,cubby", {"margin": 0.01}, "least_blocked"),
    "shipped_mix_2cm": ("tabletop,cubby", {"margin": 0.02}, "least_blocked"),
    # The shipped run's data planned to the nearest admissible solution (the former default); every mix above
    # plans to the default rule's least-blocked one, which the env hands the policy.
    "shipped_mix_nearest": ("tabletop,cubby", {}, "nearest"),
    "shipped_mix_nearest_2cm": ("tabletop,cubby", {"margin": 0.02}, "nearest"),
}
W20, W80 = (["--policy.collision_loss_weight=20"], ["--policy.collision_loss_weight=80"])
# name: (label, data mix, extra lerobot-train flags, steps as a multiple of --steps)
LEVERS = {
    "control": ("shipped mix (tabletop, cubby)", "shipped_mix", [], 1),
    "cubby": ("cubby alone", "cubby", [], 1),
    "four_families": ("all four families", "four_families", [], 1),
    "collision_w20": ("shipped mix, collision loss weight 20", "shipped_mix", W20, 1),
    "collision_w80": ("shipped mix, collision loss weight 80", "shipped_mix", W80, 1),
    # What the pretraining curve points to: more steps of the same.
    "control_4x": ("shipped mix, 4x the steps", "shipped_mix", [], 4),
    # Beside them, the fine-tuning that trains on the network's own states: "finetune_goal"'s ROPE stage (its data,
    # batch 32, rate 1e-4), --rope-updates updates.
    "rope": ("ROPE r = 0.5 (finetune_goal's stage)", "rope", [], 0),
    "rope_four_families": ("ROPE r = 0.5 on all four families", "rope", [], 0),
    # ROPE's imitation half, rollout starts and goals from data planned to the nearest goal.
    "rope_nearest": ("ROPE r = 0.5, its data planned to the nearest goal", "rope", [], 0),
    # The data expert's margin: the conservative DAgger expert's 2 cm (appendix H), and half of it.
    "margin_1cm": ("shipped mix, expert margin 1 cm", "shipped_mix_1cm", [], 1),
    "margin_2cm": ("shipped mix, expert margin 2 cm", "shipped_mix_2cm", [], 1),
    # The goal rule of the data (the env still hands the policy `task.choose_goal`'s goal).
    "nearest_goals": (
        "shipped mix, planned to the nearest goal (the shipped run's rule)",
        "shipped_mix_nearest",
        [],
        1,
    ),
    "nearest_2cm": ("shipped mix, nearest goal, expert margin 2 cm", "shipped_mix_nearest_2cm", [], 1),
    # What the pretraining curve points to, on the data that does not pull the network into the walls.
    "nearest_4x": ("shipped mix, nearest goals, 4x the steps", "shipped_mix_nearest", [], 4),
}
# Each ROPE lever is a "finetune_goal" stage (`bench_finetune_goal.STAGES`): its families and goal rule.
ROPE_STAGES = {"rope": "rope", "rope_four_families": "rope_four", "rope_nearest": "rope_nearest"}


ROPE_NOTE = """ The ROPE levers: `python -m lerobot_avoid_everything.finetune --policy.path=<shipped>
--method=rope --rope.ratio=0.5 --steps={updates} --batch_size=32`, the rate held at 1e-4, on "finetune_goal"'s data
(640 problems on 160 scenes, seed 12; tabletop and cubby, or all four families): rollouts, corrections and updates
in its minutes."""


def train_rope(work: Path, name: str, updates: int) -> tuple[Path, float]:
    """The ROPE stage of "finetune_goal" from the shipped checkpoint, on its data (seed 12, 160 scenes) of the
    lever's families: the checkpoint and the wall seconds."""
    from bench_finetune import finetune
    from bench_finetune_goal import COMMON, STAGES
    from bench_finetune_goal import data as rope_data

    stage = STAGES[ROPE_STAGES[name]]
    dataset = rope_data(work / f"{name}_data", 160, 4, stage.families, stage.goal_rule)
    flags = [*COMMON, *STAGES["rope"].flags, f"--steps={updates}", f"--save_freq={updates}"]
    ckpt, seconds, _ = finetune(CPU_CHECKPOINT, dataset, work / name, flags)
    return ckpt, seconds


def loss_terms(ckpt: Path, dataset: tuple[Path, str], n: int = 512) -> dict[str, float]:
    """The training loss's two terms for `ckpt` on `n` random frames of `dataset`'s validation split (fixed seed,
    the model in training mode as `lerobot-train` runs it): the behaviour-cloning term and the collision hinge
    before its weight."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy

    root, repo_id = dataset
    info = json.loads((root / "meta" / "info.json").read_text())
    lo, hi = (int(x) for x in info["splits"]["val"].split(":"))
    frames = LeRobotDataset(repo_id, root=root, episodes=list(range(lo, hi)))
    policy = AvoidEverythingPolicy.from_pretrained(ckpt)
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=ckpt)
    torch.manual_seed(0)
    idx = torch.randint(0, len(frames), (n,)).tolist()
    policy.train()
    with torch.no_grad():
        _, info = policy.forward(pre(torch.utils.data.default_collate([frames[i] for i in idx])))
    return {"bc": info["bc"], "collision": info["collision"], "weight": policy.config.collision_loss_weight}


def path_stats(dataset: tuple[Path, str]) -> dict[str, list[tuple[float, float]]]:
    """Per problem type ("family/type"), each episode's closest pass to the scene (m: the least sphere-model
    clearance over its frames but the first and the last, as a start or a goal near a wall is the problem's, not
    the path's) and its detour (joint-space path length over the straight distance from start to goal)."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.collision.batched import sphere_clearances

    root, repo_id = dataset
    ds = LeRobotDataset(repo_id, root=root)
    hf = ds.hf_dataset.with_format("numpy")
    q, cub, cyl = (
        torch.as_tensor(np.stack(hf[k]))
        for k in ("observation.state", "observation.scene.cuboids", "observation.scene.cylinders")
    )
    with torch.no_grad():
        least = torch.cat(
            [
                sphere_clearances(q[i : i + 4096], cub[i : i + 4096], cyl[i : i + 4096]).min(1).values
                for i in range(0, len(q), 4096)
            ]
        ).numpy()
    episode, tasks = np.asarray(hf["episode_index"]), list(ds.meta.tasks.index)
    task = np.asarray(hf["task_index"])
    out: dict[str, list[tuple[float, float]]] = {}
    for e in np.unique(episode):
        rows = np.nonzero(episode == e)[0]
        inner = least[rows[1:-1]] if len(rows) > 2 else least[rows]
        path = q[rows].double()
        detour = float((path[1:] - path[:-1]).norm(dim=1).sum() / (path[-1] - path[0]).norm().clamp_min(1e-9))
        out.setdefault(tasks[task[rows[0]]].split(":")[0].split(" ")[0], []).append((float(inner.min()), detour))
    return out


def data_table(stats: dict[str, dict[str, list[tuple[float, float]]]]) -> str:
    """Each mix's data per problem type: episodes, median closest pass (mm) and median detour."""
    keys = sorted({k for p in stats.values() for k in p})
    lines = ["| data | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for mix, p in stats.items():
        cells = [
            f"{len(p[k])}, {1000 * np.median([c for c, _ in p[k]]):.1f} mm, {np.median([d for _, d in p[k]]):.2f}x"
            if k in p
            else "–"
            for k in keys
        ]
        lines.append(f"| {mix_label(mix)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def loss_table(terms: dict[str, dict[str, float]]) -> str:
    lines = [
        "| checkpoint | collision loss weight | BC term | collision hinge | weight × hinge / loss |",
        "|---|---|---|---|---|",
    ]
    for name, t in terms.items():
        label = "pretrained (shipped)" if name == "shipped" else LEVERS[name][0]
        share = t["weight"] * t["collision"] / (t["bc"] + t["weight"] * t["collision"])
        lines.append(f"| {label} | {t['weight']:g} | {t['bc']:.4f} | {t['collision']:.2e} | {100 * share:.2f} % |")
    return "\n".join(lines)


def mix_label(mix: str) -> str:
    families, expert, goal_rule = MIXES[mix]
    notes = (["nearest goals"] if goal_rule == "nearest" else []) + (
        [f"expert margin {100 * expert['margin']:g} cm"] if "margin" in expert else []
    )
    return families + (f" ({', '.join(notes)})" if notes else "")


def mix_data(work: Path, mix: str, scenes: int) -> tuple[Path, str]:
    """The mix's expert data, built once."""
    families, expert, goal_rule = MIXES[mix]
    return data(work / "data" / mix, scenes, families, expert, goal_rule)


def pooled_pct(results: dict[str, list[dict]], key: str) -> float:
    eps = [e for family_eps in results.values() for e in family_eps]
    return 100.0 * sum(e[key] for e in eps) / len(eps)


def per_hour_table(evaluated: dict[str, dict[str, list[dict]]], minutes: dict[str, float]) -> str:
    """Each lever against the shipped checkpoint, pooled over the four families: points of success and of sphere
    collisions, and each per hour of training."""
    base = evaluated["shipped"]
    lines = [
        "| lever | training minutes (2 cores) | success % (pooled) | Δ success, points | Δ collision, points |"
        " Δ success per hour | Δ collision per hour |",
        "|---" * 7 + "|",
        f"| pretrained (shipped) | 0 | {pooled_pct(base, 'success'):.1f} | – | – | – | – |",
    ]
    for name, (label, *_) in LEVERS.items():
        if name not in evaluated:
            continue
        ds = pooled_pct(evaluated[name], "success") - pooled_pct(base, "success")
        dc = pooled_pct(evaluated[name], "sphere_collision") - pooled_pct(base, "sphere_collision")
        hours = minutes[name] / 60
        lines.append(
            f"| {label} | {minutes[name]:.0f} | {pooled_pct(evaluated[name], 'success'):.1f} | {ds:+.1f} |"
            f" {dc:+.1f} | {ds / hours:+.0f} | {dc / hours:+.0f} |"
        )
    return "\n".join(lines)


def train_levers(args, work: Path) -> tuple[dict[str, Path], dict[str, float], dict[str, int]]:
    """Each lever's checkpoint (the shipped one under "shipped"), its training minutes, and the episodes of each
    imitation mix."""
    checkpoints, minutes, episodes = {"shipped": CPU_CHECKPOINT}, {}, {}
    for name in args.levers:
        _, mix, flags, factor = LEVERS[name]
        print(f"training: {name}", flush=True)
        if mix == "rope":
            checkpoints[name], seconds = train_rope(work, name, args.rope_updates)
        else:
            dataset = mix_data(work, mix, args.scenes)
            episodes[mix] = json.loads((dataset[0] / "meta" / "info.json").read_text())["total_episodes"]
            checkpoints[name], seconds = train(dataset, work / name, factor * args.steps, args.lr, flags)
        minutes[name] = seconds / 60
    return checkpoints, minutes, episodes


def family_section(
    work: Path, checkpoints: dict[str, Path], minutes: dict[str, float], family: str, obs: str, n: int
) -> tuple[str, dict[str, list[dict]]]:
    """One family's table from one observation, a row per checkpoint, and each checkpoint's episodes."""
    rows, episodes = [], {}
    for name, ckpt in checkpoints.items():
        out = work / "eval" / (f"{name}_{family}" if obs == "scene" else f"{name}_{family}_{obs}")
        if name == "shipped":  # the same evaluation as the guard's and finetune_goal's, where one exists
            kept = [d for d in shipped_evals(family, obs) if (d / "results.json").exists()]
            out = kept[0] if kept else out
        episodes[name] = run_eval(str(ckpt), family, obs, n, ("policy",), out)["methods"]["policy"]["episodes"]
        label = "pretrained (shipped)" if name == "shipped" else LEVERS[name][0]
        rows.append(row(label, f"{minutes.get(name, 0):.0f}", episodes[name], depth=obs == "depth"))
    title = "fully observed (the scene's primitives)" if obs == "scene" else "from the depth camera"
    return f"### {family}, {title}\n\n{head(obs == 'depth')}\n" + "\n".join(rows), episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levers", nargs="+", default=list(LEVERS), choices=list(LEVERS))
    ap.add_argument("--scenes", type=int, default=400, help="scenes per data mix")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--lr", default="1e-4", help="held for the whole run")
    ap.add_argument("--rope-updates", type=int, default=75, help="the ROPE lever's policy updates")
    ap.add_argument("--problems", type=int, default=100, help="test problems per family")
    ap.add_argument("--depth-levers", nargs="*", default=["rope", "rope_four_families"], choices=list(LEVERS))
    ap.add_argument("--work", type=Path, default=Path("outputs/bench_recipe_levers"))
    ap.add_argument("--section", default="recipe_levers", help="RESULTS.md section to write")
    args = ap.parse_args()
    if not set(args.depth_levers) <= set(args.levers):
        ap.error(f"--depth-levers {args.depth_levers} must be among --levers {args.levers}")
    work = args.work.resolve()
    checkpoints, minutes, episodes = train_levers(args, work)
    evaluated: dict[str, dict[str, list[dict]]] = {}
    sections = []
    for family in FAMILIES:
        section, by_name = family_section(work, checkpoints, minutes, family, "scene", args.problems)
        sections.append(section)
        for name, eps in by_name.items():
            evaluated.setdefault(name, {})[family] = eps
    if args.depth_levers:
        depth = {name: checkpoints[name] for name in ["shipped", *args.depth_levers]}
        sections += [family_section(work, depth, minutes, f, "depth", args.problems)[0] for f in DEPTH_FAMILIES]
    control_data = mix_data(work, "shipped_mix", args.scenes)
    terms = {name: loss_terms(ckpt, control_data) for name, ckpt in checkpoints.items()}
    margin_note = ""
    if any(MIXES[m][1:] != ({}, "least_blocked") for m in episodes):  # the expert or its goals differ
        stats = {m: path_stats(mix_data(work, m, args.scenes)) for m in episodes}
        margin_note = (
            "Each mix's data (all splits), per problem type: episodes; the median of their closest pass to the"
            " scene (sphere model, the first and last frames left out); the median detour (the path's length in"
            " joint space over the straight distance from its start to its goal):\n\n" + data_table(stats) + "\n\n"
        )
    mixes = ", ".join(f"{mix_label(m)}: {n:,}" for m, n in episodes.items())
    longer = "".join(f" (“{LEVERS[n][0]}”: {LEVERS[n][3] * args.steps} steps)" for n in args.levers if LEVERS[n][3] > 1)
    title = (
        "Where the recipe's time goes: data mix, collision loss weight, steps and ROPE per hour"
        if args.section == "recipe_levers"
        else "Imitation levers: " + "; ".join(LEVERS[n][0] for n in args.levers)
    )
    section_flag = "" if args.section == "recipe_levers" else f" --section {args.section}"
    if args.work != Path("outputs/bench_recipe_levers"):
        section_flag += f" --work {args.work}"
    md = f"""## {title} (issue "The network itself collides less")

Machine: {machine()}. Command: `python benchmarks/bench_recipe_levers.py --levers {" ".join(args.levers)} --scenes
{args.scenes} --steps {args.steps} --lr {args.lr} --rope-updates {args.rope_updates} --problems {args.problems}
--depth-levers {" ".join(args.depth_levers)}{section_flag}`. Each lever: `lerobot-train
--policy.path=<shipped> --steps={args.steps} --batch_size=64`{longer}, the learning rate held at {args.lr}, on the
train split of fresh expert data of its mix ({args.scenes} scenes, 4 problems each, seed {DATA_SEED}; episodes:
{mixes}), so the levers of {args.steps} steps cost the same.{ROPE_NOTE.format(updates=args.rope_updates) if any(LEVERS[n][1] == "rope" for n in args.levers) else ""} Test: the guard benchmark's problems (seed {TEST_SEED}, {args.problems} per family),
the network alone, fully observed (and from the depth camera for {", ".join(args.depth_levers) or "none"}), the 70-step protocol. Brackets: 95 % Wilson intervals. Per hour: the pooled
change against the shipped checkpoint divided by the lever's training wall time on this machine's 2 cores.

### Each lever against the shipped checkpoint, the four families pooled

{per_hour_table(evaluated, minutes)}

{margin_note}The loss's two terms on 512 frames of the shipped mix's validation episodes (the model in training mode):

{loss_table(terms)}

{(chr(10) * 2).join(sections)}
"""
    write_section(args.section, md)
    print(md)


if __name__ == "__main__":
    main()
