"""Where the network collides (issue "The network itself collides less"): the first collision of every episode.

The shipped checkpoint (and any `--checkpoint LABEL=PATH` beside it) rolls out, the network alone and fully
observed, on the guard benchmark's test problems (seed 33000, `--problems` per family, through the evaluation
runner's own rollout). For each episode whose path collides (sphere model, as the metrics judge it) the first
colliding step is located and described:
- where: the gripper nearer where it began (on the way out) or nearer the target (on the way in), and how far
  from that end;
- the link of the deepest sphere (hand and fingers; links 5–7, the forearm and wrist; links 1–4);
- how deep it goes (< 5 mm, 5–20 mm, > 20 mm), and whether it came after the target was reached or before a
  later reach.
Beside them, the closest pass of the episodes that do not collide; and (`--obstacle-points`) the shipped
checkpoint reading its cloud more densely at run time, on the same cubby and tabletop problems. Written to
RESULTS.md, section "collision_anatomy"; the rollouts are cached under `outputs/bench_collision_anatomy/`.

Run: `python benchmarks/bench_collision_anatomy.py [--problems 100] [--obstacle-points 1024 2048]
[--checkpoint LABEL=PATH ...]`
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._results import machine, write_section  # noqa: E402
from benchmarks.bench_guard import FAMILIES, TYPES, _rate, evaluate  # noqa: E402
from benchmarks.bench_guard import SEED as TEST_SEED  # noqa: E402

DEPTHS = (0.005, 0.020)  # m: graze / bump / plough
LINK_GROUPS = {
    "hand & fingers": ("panda_hand", "panda_leftfinger", "panda_rightfinger"),
    "links 5–7": ("panda_link5", "panda_link6", "panda_link7"),
    "links 1–4": ("panda_link1", "panda_link2", "panda_link3", "panda_link4"),
}


def rollouts(checkpoint: str, family: str, n: int, cache: Path) -> list[dict]:
    """The network alone on the test problems of `family`: per episode its problem and executed `qs` (cached)."""
    import pickle

    if cache.exists():
        return pickle.loads(cache.read_bytes())
    from lerobot_avoid_everything.evaluation.runner import (
        EvalSettings,
        admissible_problems,
        fresh_problems,
        rollout_policy,
    )

    s = EvalSettings(policy_path=checkpoint, family=family, num_problems=n, seed=TEST_SEED, render_episodes=0)
    problems, seeds, _ = admissible_problems(s, fresh_problems(family, n, TEST_SEED))
    runs = rollout_policy(s, problems, progress=lambda m: print(m, flush=True), seeds=seeds)
    out = [{"problem": p, "qs": r["qs"]} for p, r in zip(problems, runs, strict=True)]
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_bytes(pickle.dumps(out))
    return out


def anatomy(problem, qs: np.ndarray) -> dict:
    """The episode's first colliding step (None without one) and what it touched; its closest pass (m)."""
    import torch

    from lerobot_avoid_everything.collision.batched import sphere_clearances
    from lerobot_avoid_everything.robot.constants import EEF_FRAME, GEOMETRY_LINKS
    from lerobot_avoid_everything.robot.kinematics import frame_pose
    from lerobot_avoid_everything.robot.spheres import sphere_model
    from lerobot_avoid_everything.task import is_reached, pose_errors_batched

    q = torch.as_tensor(qs, dtype=torch.float64)
    T = len(q)
    cub = torch.as_tensor(problem.cuboids, dtype=torch.float64)[None].expand(T, -1, -1)
    cyl = torch.as_tensor(problem.cylinders, dtype=torch.float64)[None].expand(T, -1, -1)
    clear = sphere_clearances(q, cub, cyl)
    per_step, sphere = clear.min(dim=-1)
    target = torch.as_tensor(problem.target, dtype=torch.float64)
    reached = is_reached(*pose_errors_batched(q, target[None].expand(T, -1)))
    reached[0] = False  # as the metrics: the start does not count
    hits = (per_step[1:] < 0).nonzero()[:, 0]
    out = {"type": problem.problem_type, "closest": float(per_step[1:].min()), "step": None}
    if len(hits) == 0:
        return out
    k = int(hits[0]) + 1
    first_reach = int(reached.nonzero()[0, 0]) if bool(reached.any()) else None
    p = frame_pose(q[[0, k]], EEF_FRAME)[:, :3, 3]
    link = GEOMETRY_LINKS[int(sphere_model().scene.link_ids[int(sphere[k])])]
    out.update(
        step=k,
        depth=float(-per_step[k]),
        from_start=float((p[1] - p[0]).norm()),
        to_target=float((p[1] - target[:3]).norm()),
        group=next(g for g, links in LINK_GROUPS.items() if link in links),
        after_reaching=first_reach is not None and first_reach < k,
        reached_later=first_reach is not None and first_reach > k,
    )
    return out


def way_out(a: dict) -> bool:
    """The first collision came nearer the gripper's start than its target."""
    return a["from_start"] < a["to_target"]


def _pct(k: int, n: int) -> str:
    return f"{100.0 * k / n:.0f}" if n else "–"


def row(label: str, family: str, items: list[dict]) -> str:
    hit = [a for a in items if a["step"] is not None]
    free = [a["closest"] for a in items if a["step"] is None]
    n = len(hit)
    steps = np.array([a["step"] for a in hit]) if hit else np.zeros(1)
    cells = [label, family, str(len(items)), f"{n} ({_pct(n, len(items))} %)"]
    cells.append(
        f"{np.median(steps):.0f} [{np.percentile(steps, 25):.0f}, {np.percentile(steps, 75):.0f}]" if hit else "–"
    )
    cells += [_pct(sum(way_out(a) for a in hit), n)]
    near = [min(a["from_start"], a["to_target"]) for a in hit]
    cells.append(f"{100 * np.median(near):.0f}" if hit else "–")
    cells += [_pct(sum(a["group"] == g for a in hit), n) for g in LINK_GROUPS]
    lo, hi = DEPTHS
    depths = [a["depth"] for a in hit]
    cells += [_pct(sum(d < lo for d in depths), n), _pct(sum(lo <= d < hi for d in depths), n)]
    cells += [_pct(sum(d >= hi for d in depths), n)]
    cells += [_pct(sum(a["after_reaching"] for a in hit), n), _pct(sum(a["reached_later"] for a in hit), n)]
    cells.append(f"{1000 * np.median(free):.0f}" if free else "–")
    return "| " + " | ".join(cells) + " |"


HEAD = (
    "| checkpoint | family | n | colliding episodes | first collision step, median [IQR] | on the way out % |"
    " gripper to the nearer end, cm (median) | hand & fingers % | links 5–7 % | links 1–4 % | < 5 mm deep % | 5–20 mm % | > 20 mm % |"
    " after reaching (a success) % | reached later (a failure) % | closest pass of the others, mm (median) |\n"
    + "|---" * 16
    + "|"
)


def denser(n_points: int, family: str, n: int, work: Path) -> list[dict]:
    """The shipped checkpoint with `num_obstacle_points = n_points` at run time (a copy of it whose config says
    so): its episodes on the test problems of `family`."""
    import shutil

    from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT

    ckpt = work / f"shipped_{n_points}_points"
    if not ckpt.exists():
        shutil.copytree(CPU_CHECKPOINT, ckpt)
        cfg = json.loads((ckpt / "config.json").read_text())
        (ckpt / "config.json").write_text(json.dumps({**cfg, "num_obstacle_points": n_points}, indent=2))
    out = work / f"points_{n_points}_{family}"
    return evaluate(str(ckpt), family, "scene", n, ("policy",), out)["methods"]["policy"]["episodes"]


def points_table(counts: list[int], n: int, work: Path) -> str:
    from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT

    trained = json.loads((CPU_CHECKPOINT / "config.json").read_text())["num_obstacle_points"]
    rows = ["| obstacle points | family | n | success % | reached % | collision % (spheres) |", "|---" * 6 + "|"]
    for count in [trained, *counts]:
        for family in ("cubby", "tabletop"):
            eps = denser(count, family, n, work)
            cells = [f"{count}{' (trained)' if count == trained else ''}", family, str(len(eps))]
            cells += [_rate(eps, k) for k in ("success", "reached", "sphere_collision")]
            rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main() -> None:
    from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=100, help="test problems per family")
    ap.add_argument("--checkpoint", action="append", default=[], help="LABEL=PATH, beside the shipped one")
    ap.add_argument("--obstacle-points", type=int, nargs="*", default=[1024, 2048], help="run-time cloud sizes")
    ap.add_argument("--work", type=Path, default=Path("outputs/bench_collision_anatomy"))
    args = ap.parse_args()
    checkpoints = {"pretrained (shipped)": str(CPU_CHECKPOINT)}
    for spec in args.checkpoint:
        label, sep, path = spec.rpartition("=")
        if not sep or not Path(path).is_dir():
            raise SystemExit(f"--checkpoint wants LABEL=PATH to a pretrained_model folder, got {spec!r}")
        checkpoints[label] = path
    rows, by_type = [], []
    for label, path in checkpoints.items():
        slug = re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")
        for family in FAMILIES:
            runs = rollouts(path, family, args.problems, args.work / f"{slug}_{family}_{args.problems}.pkl")
            items = [anatomy(r["problem"], r["qs"]) for r in runs]
            rows.append(row(label, family, items))
            if family == "cubby":
                by_type += [row(label, f"cubby {t}", [a for a in items if a["type"] == t]) for t in TYPES]
    points = points_table(args.obstacle_points, args.problems, args.work) if args.obstacle_points else ""
    extra = "".join(f" --checkpoint '{k}=<path>'" for k in list(checkpoints)[1:])
    md = f"""## Where the network collides: the first collision of each episode (issue "The network itself collides less")

Machine: {machine()}. Command: `python benchmarks/bench_collision_anatomy.py --problems {args.problems}
--obstacle-points {" ".join(map(str, args.obstacle_points))}{extra}`.
The network alone, fully observed, on the guard benchmark's test problems (seed {TEST_SEED}, {args.problems} per
family; the same episodes as "guard" and "finetune_goal"), the 70-step protocol. For every episode whose path
collides (sphere model), its first colliding step: where (the gripper nearer where it began, on the way out, or
nearer the target, on the way in; and its distance to that end), the link of the deepest sphere,
how deep, and when against reaching: after the target was reached (the episode still counts as a success, as
the metrics judge it) or before a later reach (a failure that reached).
Last column: over the episodes that never collide, the median of their closest pass to an obstacle.

{HEAD}
{chr(10).join(rows)}

### Cubby by problem type

{HEAD}
{chr(10).join(by_type)}
{"" if not points else chr(10) + "### The shipped checkpoint reading a denser cloud at run time" + chr(10) * 2 + points}
"""
    write_section("collision_anatomy", md)
    print(md)


if __name__ == "__main__":
    main()
