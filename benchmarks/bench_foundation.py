"""Speed of the foundation layers: forward kinematics, obstacle-cloud sampling, collision checking.

`python benchmarks/bench_foundation.py` rewrites the `foundation` section of benchmarks/RESULTS.md.
Everything runs on one thread ("per core"). Baselines, in the same process:
- FK: frankik's C++ forward kinematics (one configuration per call), and the project's compiled (numba) FK;
- sampling: a per-scene, per-primitive loop over trimesh's sampler (the way the reference code builds clouds);
- collision: the batched torch path, and the former planner path (from the repository's history), against the
  planner path on the same scene and configurations.
"""

from __future__ import annotations

import inspect
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import former_module, machine, rate, write_section  # noqa: E402

import lerobot_avoid_everything.collision.fast as fast  # noqa: E402
from lerobot_avoid_everything.collision.batched import scene_collision, self_collision  # noqa: E402
from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker, _fk, _RobotArrays  # noqa: E402
from lerobot_avoid_everything.geometry import Cuboid, Cylinder, pack_scene, sample_scene_surface  # noqa: E402
from lerobot_avoid_everything.geometry.transforms import quaternion_to_matrix  # noqa: E402
from lerobot_avoid_everything.robot import constants as C  # noqa: E402
from lerobot_avoid_everything.robot.kinematics import link_poses  # noqa: E402
from lerobot_avoid_everything.robot.spheres import sphere_model  # noqa: E402
from lerobot_avoid_everything.scenes import sample_scene_and_problems  # noqa: E402
from lerobot_avoid_everything.scenes.base import yaw_quaternion  # noqa: E402

# The checker before the edge validator and the pruned tests: the baseline of the collision rows.
FORMER_CHECKER = "09c3a96"
# The checker before the broad-phase grid and the self-collision-first order (the previous stop).
PREVIOUS_CHECKER = "233a7e0"


def objects_scene(rng: np.random.Generator, n_cuboids: int, n_cylinders: int) -> tuple[np.ndarray, np.ndarray]:
    """Small objects (3–12 cm) scattered 0.35–1.0 m from the base: many configurations stay free."""

    def centre() -> np.ndarray:
        r, a = rng.uniform(0.35, 1.0), rng.uniform(-np.pi, np.pi)
        return np.array([r * np.cos(a), r * np.sin(a), rng.uniform(0.0, 1.0)])

    cubs = [
        Cuboid(centre(), rng.uniform(0.03, 0.12, 3), yaw_quaternion(float(rng.uniform(-np.pi, np.pi))))
        for _ in range(n_cuboids)
    ]
    cyls = [
        Cylinder(centre(), float(rng.uniform(0.02, 0.06)), float(rng.uniform(0.03, 0.12))) for _ in range(n_cylinders)
    ]
    return pack_scene(cubs, cyls)


def bench_fk(rng: np.random.Generator) -> list[str]:
    import frankik

    rows = []
    r = _RobotArrays.get()
    T = np.empty((len(r.kin_parent), 3, 4))
    q1 = rng.uniform(C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER, 7)
    numba_rate = rate(lambda: _fk(q1, r.kin_parent, r.kin_origin, r.kin_joint, T), 1)
    frankik_rate = rate(lambda: frankik.fk(q1), 1)
    for B in (1, 1000):
        q = torch.as_tensor(rng.uniform(C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER, (B, 7)), dtype=torch.float32)
        with torch.no_grad():
            fk_rate = rate(lambda q=q: link_poses(q), B)
        qg = q.clone().requires_grad_(True)

        def fwd_bwd(qg=qg):
            link_poses(qg)[..., :3, 3].sum().backward()

        grad_rate = rate(fwd_bwd, B)
        rows.append(
            f"| pytorch-kinematics FK, all 11 links, float32, B = {B} | {fk_rate:,.0f} | {grad_rate:,.0f} |"
            f" {fk_rate / frankik_rate:.3g}x frankik (C++, B = 1) |"
        )
    rows.append(
        f"| compiled (numba) FK of the planner path, B = 1 | {numba_rate:,.0f} | – | {numba_rate / frankik_rate:.3g}x frankik |"
    )
    rows.append(f"| frankik C++ FK (end effector only), B = 1, baseline | {frankik_rate:,.0f} | – | 1x |")
    return rows


def _reference_style_sampling(scenes: list[tuple[np.ndarray, np.ndarray]], n: int, seed: int) -> list[np.ndarray]:
    import trimesh

    from lerobot_avoid_everything.geometry.scene import unpack_scene

    rng = np.random.default_rng(seed)
    clouds = []
    for cub, cyl in scenes:
        cubs, cyls = unpack_scene(cub, cyl)
        prims = cubs + cyls
        areas = np.array([p.surface_area for p in prims])
        counts = rng.multinomial(n, areas / areas.sum())
        parts = []
        for p, k in zip(prims, counts, strict=True):
            mesh = (
                trimesh.creation.box(extents=p.size)
                if isinstance(p, Cuboid)
                else trimesh.creation.cylinder(radius=p.radius, height=p.height)
            )
            pts, _ = trimesh.sample.sample_surface(mesh, int(k), seed=int(rng.integers(1 << 31)))
            R = quaternion_to_matrix(torch.tensor(p.quaternion_wxyz, dtype=torch.float64)).numpy()
            parts.append(pts @ R.T + np.asarray(p.center))
        clouds.append(np.concatenate(parts))
    return clouds


def bench_sampling(rng: np.random.Generator) -> list[str]:
    rows = []
    n, batch = 4096, 50
    scenes = [objects_scene(rng, 14, 6) for _ in range(batch)]
    cub = torch.as_tensor(np.stack([s[0] for s in scenes]))
    cyl = torch.as_tensor(np.stack([s[1] for s in scenes]))
    g = torch.Generator().manual_seed(0)
    baseline = rate(lambda: _reference_style_sampling(scenes[:5], n, 0), 5, warmup=1)
    for B in (1, batch):
        ours = rate(lambda B=B: sample_scene_surface(cub[:B], cyl[:B], n, g), B)
        rows.append(f"| batched torch sampler, B = {B} | {ours:,.0f} | {ours / baseline:.1f}x |")
    rows.append(f"| per-primitive trimesh loop (reference style), baseline | {baseline:,.0f} | 1x |")
    return rows


def _planner_rates(checkers: dict, mixed: np.ndarray, free: np.ndarray, rounds: int = 3) -> dict:
    """Per checker: configurations/s of a random batch, of a free batch, of one `is_valid` call each, and edges/s.
    The checkers take turns for `rounds` rounds and each keeps its best: this machine's speed drifts over
    seconds, and a baseline timed after the new path would see other seconds than it did."""
    tests = (
        (lambda c: c.valid_batch(mixed), len(mixed)),
        (lambda c: c.valid_batch(free), len(free)),
        (lambda c: [c.is_valid(q) for q in mixed[:2000]], 2000),
        (lambda c: [c.motion_valid(free[i], free[i + 1], 0.05) for i in range(200)], 200),
    )
    best = {name: [0.0] * len(tests) for name in checkers}
    for _ in range(rounds):
        for name, checker in checkers.items():
            for k, (fn, n) in enumerate(tests):
                best[name][k] = max(best[name][k], rate(lambda fn=fn, checker=checker: fn(checker), n, 0.5))
    return best


def _checkers(cub: np.ndarray, cyl: np.ndarray, former: dict) -> dict:
    checkers = {"new": PlannerCollisionChecker(cub, cyl, margin=0.005)}
    checkers.update({rev: module.PlannerCollisionChecker(cub, cyl, margin=0.005) for rev, module in former.items()})
    return checkers


def _every_pair(pair_groups: np.ndarray) -> np.ndarray:
    """The pair groups without the self test's shortcuts (`fast._self_tables`): every group tested."""
    return np.concatenate([pair_groups[:, :4], np.full((len(pair_groups), 1), -1)], axis=1)


def _stage_costs(cub: np.ndarray, cyl: np.ndarray, free: np.ndarray, rounds: int = 5) -> list[str]:
    """ns per collision-free configuration of each stage of the planner path, by removing stages one at a time
    from the compiled batch check (its arrays replaced by name)."""
    names = list(inspect.signature(fast._batch_valid.py_func).parameters)[1:-1]
    scene_only = list(PlannerCollisionChecker(cub, cyl, margin=0.005, self_collision=False)._args)
    full = list(PlannerCollisionChecker(cub, cyl, margin=0.005)._args)

    def without(args: list, **empty: np.ndarray) -> list:
        args = list(args)
        for name, value in empty.items():
            args[names.index(name)] = value
        return args

    variants = {
        "kinematics": without(scene_only, check_order=scene_only[names.index("check_order")][:0]),
        "cells": without(scene_only, cell_start=np.zeros_like(scene_only[names.index("cell_start")])),
        "bounds": without(scene_only, link_clusters=np.zeros_like(scene_only[names.index("link_clusters")])),
        "scene": scene_only,
        "full": full,
        "every pair": without(full, pair_groups=_every_pair(full[names.index("pair_groups")])),
    }
    out = np.empty(len(free), dtype=np.int64)
    best = dict.fromkeys(variants, math.inf)
    for _ in range(rounds):
        for name, args in variants.items():
            t0 = time.perf_counter()
            fast._batch_valid(free, *args, out)
            best[name] = min(best[name], (time.perf_counter() - t0) / len(free) * 1e9)
    stages = [
        ("forward kinematics and the call (no scene, no self-collision)", best["kinematics"]),
        ("link bounds placed and their grid cells found", best["cells"] - best["kinematics"]),
        (
            "bound tests against the listed primitives (sphere, box, SDF of the link bound)",
            best["bounds"] - best["cells"],
        ),
        ("cluster and sphere SDFs", best["scene"] - best["bounds"]),
        ("self-collision", best["full"] - best["scene"]),
        ("total", best["full"]),
        (
            "(self-collision with every listed pair group tested: no separation tables or skipped pairs)",
            best["every pair"] - best["scene"],
        ),
    ]
    return [f"| {what} | {ns:,.0f} |" for what, ns in stages]


def bench_collision(rng: np.random.Generator) -> tuple[list[str], list[str], str]:
    cub, cyl = objects_scene(rng, 20, 10)
    former = {
        rev: former_module("lerobot_avoid_everything/collision/fast.py", rev, f"former_fast_{rev}")
        for rev in (PREVIOUS_CHECKER, FORMER_CHECKER)
    }
    qs = rng.uniform(C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER, (400_000, 7))

    def verdicts(checkers: dict, what: str) -> np.ndarray:
        valid = checkers["new"].valid_batch(qs)
        for rev in former:
            if not np.array_equal(valid, checkers[rev].valid_batch(qs)):
                raise AssertionError(f"the planner path's verdicts differ from commit {rev}'s ({what})")
        return valid

    checkers = _checkers(cub, cyl, former)
    valid = verdicts(checkers, "30 primitives")
    free = qs[valid][:100_000]
    mixed = qs[:100_000]
    rows = []
    r = _planner_rates(checkers, mixed, free)
    B = 1000
    qt = torch.as_tensor(mixed[:B], dtype=torch.float32)  # the training / metrics dtype
    cubt = torch.as_tensor(cub)[None].expand(B, -1, -1)
    cylt = torch.as_tensor(cyl)[None].expand(B, -1, -1)
    with torch.no_grad():
        torch_rate = rate(lambda: scene_collision(qt, cubt, cylt, 0.005) | self_collision(qt), B)
    cases = [
        f"batch of random configurations ({100 * valid.mean():.0f} % valid)",
        "batch of collision-free configurations (no early exit)",
        "one `is_valid` call per configuration (Python loop)",
        "`motion_valid` edges between free configurations (0.05 rad)",
    ]
    for k, what in enumerate(cases):
        unit = " edges/s" if k == 3 else ""
        new, prev, old = r["new"][k], r[PREVIOUS_CHECKER][k], r[FORMER_CHECKER][k]
        rows.append(
            f"| planner path, {what} | {new:,.0f}{unit} | {prev:,.0f}{unit} | {old:,.0f}{unit} | {new / old:.2f}x "
            f"| {new / torch_rate:.0f}x |"
        )
    rows.append(
        f"| batched torch path (scene + self), B = {B}, float32, baseline | {torch_rate:,.0f} | – | – | – | 1x |"
    )
    stages = _stage_costs(cub, cyl, np.ascontiguousarray(free))
    clutter_random = r["new"][0]
    # The expert's scenes are shelves and boxes: large thin primitives, where the box test matters most.
    scene, _ = sample_scene_and_problems("cubby", rng, 1)
    cub, cyl = scene.arrays()
    checkers = _checkers(cub, cyl, former)
    valid = verdicts(checkers, "cubby")
    free, mixed = qs[valid][:100_000], qs[:100_000]
    r = _planner_rates(checkers, mixed, free)
    n_prims = int((np.abs(cub).sum(1) > 0).sum() + (np.abs(cyl).sum(1) > 0).sum())
    for k, what in enumerate(("random configurations", "collision-free configurations")):
        new, prev, old = r["new"][k], r[PREVIOUS_CHECKER][k], r[FORMER_CHECKER][k]
        rows.append(
            f"| planner path, a cubby scene ({n_prims} primitives), {what} | {new:,.0f} | {prev:,.0f} | {old:,.0f} "
            f"| {new / old:.2f}x | – |"
        )
    return rows, stages, _goal_reading(clutter_random, r["new"][0], n_prims)


def _goal_reading(clutter: float, cubby: float, n_cubby: int, goal: float = 1e6) -> str:
    def met(rate: float) -> str:
        return f"{rate:,.0f}, {'met' if rate >= goal else 'not met'}"

    return (
        f"The goal of {goal:,.0f} random configurations/s per core: 30 primitives {met(clutter)}; the cubby scene "
        f"({n_cubby} primitives) {met(cubby)}."
    )


def main() -> None:
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    m = sphere_model()
    fk_rows = bench_fk(rng)
    sampling_rows = bench_sampling(rng)
    collision_rows, stage_rows, goal = bench_collision(rng)
    robot = fast._RobotArrays.get()
    n_free = int((robot.pair_groups[:, 4] == fast._SELF_FREE).sum())
    n_groups, band_mm = len(robot.pair_groups), 1000 * robot.self_table_grid[:, 4].max()
    md = f"""## Foundation: kinematics, sampling, collision

Machine: {machine()}, measured on 1 thread. Command: `python benchmarks/bench_foundation.py`.

| forward kinematics | configurations/s | with backward | ratio |
|---|---|---|---|
{chr(10).join(fk_rows)}

| obstacle clouds (4,096 points, 20 primitives) | clouds/s | ratio |
|---|---|---|
{chr(10).join(sampling_rows)}

| collision, 30 primitives (20 boxes, 10 cylinders), {m.scene.num_spheres:,} scene spheres, {len(m.self_pairs):,} self pairs, 5 mm margin | configurations/s | previous planner path ({PREVIOUS_CHECKER}) | former planner path ({FORMER_CHECKER}) | ratio to former | ratio to torch |
|---|---|---|---|---|---|
{chr(10).join(collision_rows)}

Where a collision-free configuration's time goes in the 30-primitive scene (stages removed one at a time, best
of five rounds):

| stage | ns per configuration |
|---|---|
{chr(10).join(stage_rows)}

All three planner paths give the same verdict on all 400,000 random configurations, in both scenes (the
benchmark checks it). The previous and former paths are `collision/fast.py` at commits {PREVIOUS_CHECKER} and
{FORMER_CHECKER}, imported from the repository's history; the three take turns, each keeping its best of three
rounds. The planner path tests self-collision first (distal link pairs first: the forearm against the flange
and hand collides in about a third of random configurations): link-pair bounds, then per sphere the other
link's bound, then its pairs. Link pairs two or three joints apart depend on those angles only: built once,
a grid over them shows {n_free} of the {n_groups} link pairs apart everywhere within the joint limits (skipped there, tested
beyond them), and a table over (q6, q7) decides the forearm against flange, hand and fingers wherever its nearest
node is more than its {band_mm:.1f} mm band from contact (a bound on how far a sphere moves between nodes; the pairs are
tested within it). Both are exact: a test compares them with testing every pair, inside and beyond the limits.
The scene test looks up each link's bounding-sphere centre in a 10 cm grid built
per checker, whose cells list the primitives that a link bound in the cell can pass the sphere and box tests
against (conservative; a test checks it, and the verdicts are those of testing all 30), then tests the
primitive's bounding sphere, its axis-aligned box, its SDF, the link's clusters of about 16 scene spheres and
their spheres. {goal} The stage table says where the time goes (the cluster and sphere SDFs are the fine
{m.scene.num_spheres:,}-sphere model near the obstacles). Tried and dropped, no faster here: a four-lane SIMD version over
configurations (numba's loop vectoriser leaves such short lane loops scalar; its SLP vectoriser, which packs
them, is off by default, `NUMBA_SLP_VECTORIZE`), a vectorised any-primitive-near pass per link, bounds around
chains of links, and forward kinematics that skips the zeros of the joint origins (0.04 µs, and results that
differ from the description's in the last bits).
"""
    write_section("foundation", md)
    print(md)


if __name__ == "__main__":
    main()
