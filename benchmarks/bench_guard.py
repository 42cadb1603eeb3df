"""The run-time guard (`collision.guard`): the network alone against the same checkpoint through the guard.

On fresh problems of every family (a seed never used for training data), through the evaluation runner:
- fully observed (the scene's primitives), `policy` and `policy_guarded`, 100 problems per family;
- from the randomised depth camera, the same two beside OctoMap + RRTConnect on the same frames (the first
  `--octomap-problems` of them), every collision counted as with seen geometry (a colliding sphere within 1 cm
  of a point of the cloud the policy was given) or unseen;
- the guard's cost per step at batch 1 by verdict, from primitives and from a 4,096-point cloud, on states of
  guarded rollouts, against the probe of the issue (30 Adam steps in torch float64 from the action on
  `sum relu(margin - clearance) + |x - a|^2`, timed on the same states), and the whole `select_action` at batch
  1 and 8 with and without the guard.
Results land under `outputs/bench_guard/<name>/` (a rerun keeps the evaluations already written) and in
RESULTS.md (section `--name`, default "guard").

Run: `python benchmarks/bench_guard.py [--checkpoint PATH] [--problems 100] [--octomap-problems 50]`
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._results import machine, write_section  # noqa: E402
from benchmarks.bench_shipped import wilson  # noqa: E402

SEED = 33000  # fresh problems: the training data's seeds are small, the shipped benchmark's 90000
FAMILIES = ("tabletop", "cubby", "merged_cubby", "dresser")
DEPTH_FAMILIES = ("tabletop", "cubby", "merged_cubby", "dresser")
TYPES = ("neutral-goal", "neutral-start", "task-oriented")


def evaluate(
    checkpoint: str, family: str, obs_type: str, n: int, methods: tuple[str, ...], out: Path, seed: int = SEED
) -> dict:
    from lerobot_avoid_everything.evaluation.runner import EvalSettings
    from lerobot_avoid_everything.evaluation.runner import evaluate as run

    path = out / "results.json"
    if path.exists():
        kept = json.loads(path.read_text())
        same = kept["settings"]["num_problems"] == n and kept["settings"]["seed"] == seed
        if set(kept["methods"]) >= set(methods) and same:
            return kept
    s = EvalSettings(
        methods=methods,
        policy_path=checkpoint,
        family=family,
        num_problems=n,
        seed=seed,
        obs_type=obs_type,
        render_episodes=0,
        output_dir=str(out),
    )
    t0 = time.perf_counter()
    results = run(s, progress=lambda m: print(m, flush=True))
    results["wall_s"] = time.perf_counter() - t0
    path.write_text(json.dumps(results, indent=1, default=str))
    return results


def _rate(episodes: list[dict], key: str) -> str:
    k, n = sum(bool(e.get(key)) for e in episodes), len(episodes)
    if n == 0:
        return "–"
    lo, hi = wilson(k, n)
    return f"{100.0 * k / n:.0f} [{max(lo, 0.0):.0f}, {min(hi, 100.0):.0f}]"


def _row(method: str, family: str, episodes: list[dict], depth: bool) -> str:
    by_type = [_rate([e for e in episodes if e["problem_type"] == t], "success") for t in TYPES]
    from lerobot_avoid_everything.results_table import guard_step_pct

    shares = guard_step_pct(episodes)
    changed, held = (f"{v:.1f}" for v in shares) if shares else ("–", "–")
    cells = [
        method,
        family,
        str(len(episodes)),
        *by_type,
        _rate(episodes, "success"),
        _rate(episodes, "reached"),
        _rate(episodes, "sphere_collision"),
        _rate(episodes, "mesh_collision"),
        _rate(episodes, "self_collision"),
    ]
    if depth:
        cells += [_rate(episodes, "seen_collision"), _rate(episodes, "unseen_collision_only")]
    cells += [changed, held]
    return "| " + " | ".join(cells) + " |"


def table(results: list[tuple[str, dict]], depth: bool) -> str:
    head = ["method", "family", "n", *(f"{t} success %" for t in TYPES), "all success %", "reached %"]
    head += ["collision % (spheres)", "collision % (meshes)", "self-collision %"]
    if depth:
        head += ["collision % with seen geometry", "collision % with unseen geometry only"]
    head += ["guard changed % of steps", "guard held % of steps"]
    rows = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for family, r in results:
        for method, entry in r["methods"].items():
            rows.append(_row(method, family, entry["episodes"], depth))
    return "\n".join(rows)


# -- timing ----------------------------------------------------------------------------------------------------
def _samples(checkpoint: str, obs_type: str, n_problems: int) -> list[tuple]:
    """`(q, network action, obstacles arrays, observation)` along guarded rollouts of cubby problems: the
    states the guard meets in use, near the shelves."""
    import torch
    from lerobot.envs.utils import preprocess_observation

    from lerobot_avoid_everything.collision.guard import guard, observed_obstacles
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, _env, fresh_problems
    from lerobot_avoid_everything.policy.loading import load_policy

    policy, pre, post = load_policy(checkpoint, guard=False)
    s = EvalSettings(methods=("policy",), policy_path=checkpoint, family="cubby", obs_type=obs_type, seed=SEED + 7)
    out = []
    for i, p in enumerate(fresh_problems("cubby", n_problems, SEED + 7)):
        env, obs = _env(s, p, SEED + 7 + i)
        for _ in range(40):
            batch = pre(preprocess_observation({k: v[None] for k, v in obs.items()}))
            with torch.inference_mode():
                a = post(policy.select_action(batch))[0].double().numpy()
            q = obs["agent_pos"].astype(np.float64)
            arrays = (
                {"cloud": obs["environment_state"]}
                if obs_type == "depth"
                else {"cuboids": obs["scene.cuboids"], "cylinders": obs["scene.cylinders"]}
            )
            r = guard(q, a, observed_obstacles(**arrays))
            out.append((q, a, arrays, obs))
            obs, _, terminated, truncated, _ = env.step(r.q)
            if terminated or truncated:
                break
        env.close()
    return out


def _probe(q, a, arrays, margin: float) -> None:
    """The issue's probe: 30 Adam steps in torch float64 on sum relu(margin - clearance) + |x - a|^2 from `a`."""
    import torch

    from lerobot_avoid_everything.collision.batched import sphere_clearances
    from lerobot_avoid_everything.robot.spheres import sphere_centers, sphere_tensors

    a_t = torch.as_tensor(a)[None]
    x = a_t.clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=1e-2)
    if "cloud" in arrays:
        cloud = torch.as_tensor(np.asarray(arrays["cloud"], dtype=np.float64))
        _, radii, _ = sphere_tensors("cpu", torch.float64, "scene")

        def clearance(x):
            return torch.cdist(sphere_centers(x, "scene")[0], cloud).amin(dim=1) - radii

    else:
        cub = torch.as_tensor(np.asarray(arrays["cuboids"], dtype=np.float64))[None]
        cyl = torch.as_tensor(np.asarray(arrays["cylinders"], dtype=np.float64))[None]

        def clearance(x):
            return sphere_clearances(x, cub, cyl)[0]

    with torch.no_grad():
        if bool((clearance(a_t) >= margin).all()):
            return  # a clear step costs the probe one clearance evaluation
    for _ in range(30):
        opt.zero_grad()
        loss = torch.relu(margin - clearance(x)).sum() + (x - a_t).square().sum()
        loss.backward()
        opt.step()


def timing(checkpoint: str, n_problems: int) -> dict:
    import torch

    from lerobot_avoid_everything.collision.guard import CLEAR, guard, observed_obstacles

    out: dict = {}
    for obs_type in ("scene", "depth"):
        samples = _samples(checkpoint, obs_type, n_problems)
        per_status: dict[str, list[float]] = {}
        probe: dict[str, list[float]] = {}
        for q, a, arrays, _ in samples:
            obstacles = observed_obstacles(**arrays)
            t0 = time.perf_counter()
            r = guard(q, a, obstacles)
            dt = time.perf_counter() - t0
            kind = "unchanged" if r.status == CLEAR else "changed"
            per_status.setdefault(kind, []).append(dt)
            t0 = time.perf_counter()
            _probe(q, a, arrays, obstacles.margin)
            probe.setdefault(kind, []).append(time.perf_counter() - t0)
        out[obs_type] = {
            kind: {
                "n": len(v),
                "median_ms": 1e3 * float(np.median(v)),
                "p95_ms": 1e3 * float(np.percentile(v, 95)),
                "max_ms": 1e3 * float(np.max(v)),
                "probe_median_ms": 1e3 * float(np.median(probe[kind])),
            }
            for kind, v in per_status.items()
        }
        out[obs_type]["select_action"] = _select_action_ms(checkpoint, samples)
    out["threads"] = torch.get_num_threads()
    return out


def _select_action_ms(checkpoint: str, samples: list[tuple]) -> dict:
    """Median ms of one `select_action` (processors included) at batch 1 and 8, with and without the guard."""
    import torch
    from lerobot.envs.utils import preprocess_observation

    from lerobot_avoid_everything.policy.loading import load_policy

    obs = [s[3] for s in samples]
    out = {}
    for guard in (False, True):
        policy, pre, post = load_policy(checkpoint, guard=guard)
        for b in (1, 8):
            batches = [
                pre(preprocess_observation({k: np.stack([o[k] for o in obs[i : i + b]]) for k in obs[0]}))
                for i in range(0, min(len(obs), 24 * b) - b + 1, b)
            ]
            times = []
            for batch in batches:
                t0 = time.perf_counter()
                with torch.inference_mode():
                    post(policy.select_action(batch))
                times.append(time.perf_counter() - t0)
            out[f"{'guard' if guard else 'network'}_batch{b}_ms"] = 1e3 * float(np.median(times[1:]))
    return out


def timing_table(t: dict) -> str:
    rows = [
        "| obstacles | step | n | guard median ms | p95 ms | max ms | probe median ms | probe / guard |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for obs_type, label in (("scene", "primitives"), ("depth", "4,096-point cloud")):
        for kind in ("unchanged", "changed"):
            v = t[obs_type].get(kind)
            if v:
                rows.append(
                    f"| {label} | {kind} | {v['n']} | {v['median_ms']:.2f} | {v['p95_ms']:.2f} | {v['max_ms']:.2f} |"
                    f" {v['probe_median_ms']:.1f} | {v['probe_median_ms'] / v['median_ms']:.0f}x |"
                )
    rows += ["", "| obstacles | network, batch 1 | + guard, batch 1 | network, batch 8 | + guard, batch 8 |"]
    rows.append("|---|---|---|---|---|")
    for obs_type, label in (("scene", "primitives"), ("depth", "cloud")):
        s = t[obs_type]["select_action"]
        rows.append(
            f"| {label} | {s['network_batch1_ms']:.1f} ms | {s['guard_batch1_ms']:.1f} ms | "
            f"{s['network_batch8_ms']:.1f} ms | {s['guard_batch8_ms']:.1f} ms |"
        )
    return "\n".join(rows)


def main() -> None:
    from lerobot_avoid_everything.checkpoints import cpu_checkpoint

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="a pretrained_model folder (default: the shipped checkpoint)")
    ap.add_argument("--problems", type=int, default=100)
    ap.add_argument("--octomap-problems", type=int, default=50)
    ap.add_argument("--timing-problems", type=int, default=12)
    ap.add_argument("--name", default="guard")
    args = ap.parse_args()
    flag = f"--checkpoint {args.checkpoint} " if args.checkpoint else ""
    args.checkpoint = args.checkpoint or str(cpu_checkpoint())
    root = Path("outputs") / "bench_guard" / args.name
    both = ("policy", "policy_guarded")
    scene = [(f, evaluate(args.checkpoint, f, "scene", args.problems, both, root / f"{f}_scene")) for f in FAMILIES]
    depth = []
    for f in DEPTH_FAMILIES:
        r = evaluate(args.checkpoint, f, "depth", args.problems, both, root / f"{f}_depth")
        depth.append((f, r))
        if f in ("tabletop", "cubby") and args.octomap_problems:
            o = evaluate(
                args.checkpoint, f, "depth", args.octomap_problems, ("octomap_rrtconnect",), root / f"{f}_octomap"
            )
            depth.append((f, o))
    t = timing(args.checkpoint, args.timing_problems)
    (root / "timing.json").write_text(json.dumps(t, indent=1))
    md = f"""## The run-time guard: the network alone against the network through the guard

Machine: {machine()}. Command: `python benchmarks/bench_guard.py {flag}--problems {args.problems}
--octomap-problems {args.octomap_problems}` ({"the shipped checkpoint" if not flag else "that checkpoint"}). Fresh problems (seed {SEED}, never in the training
data), one per scene, the same problems for every method of a family; the 70-step protocol, the env's exact step.
`policy` is the network alone (the paper's protocol), `policy_guarded` the same checkpoint through
`collision.guard` (3 mm from the primitives, 1 cm from a cloud's points). Success: reached (1 cm, 15°) with no
sphere-model collision up to that step. Brackets: 95 % Wilson intervals. "Guard changed": steps it projected or
shortened; "held": steps it kept the arm where it was.

### Fully observed (the scene's primitives)

{table(scene, depth=False)}

### From the depth camera (the cloud the policy is given; OctoMap + RRTConnect on the same frames)

A collision is "with seen geometry" when a colliding sphere lies within 1 cm of a point of the policy's cloud;
"unseen only" when every colliding step touches only what the cloud does not show.

{table(depth, depth=True)}

### Cost per step (batch 1, {t["threads"]} torch threads; the guard in numba, the probe in torch float64)

States of guarded cubby rollouts ({args.timing_problems} problems, up to 40 steps each); "changed" are the steps
the guard projected, shortened or held. The probe is the issue's first wrapper, timed on the same
states in the same process.

{timing_table(t)}
"""
    write_section(args.name, md)
    print(md)


if __name__ == "__main__":
    main()
