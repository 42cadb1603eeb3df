"""Speed of the foundation layers: forward kinematics, obstacle-cloud sampling, collision checking.

`python benchmarks/bench_foundation.py` rewrites the `foundation` section of benchmarks/RESULTS.md.
Everything runs on one thread ("per core"). Baselines, in the same process:
- FK: frankik's C++ forward kinematics (one configuration per call), and the project's compiled (numba) FK;
- sampling: a per-scene, per-primitive loop over trimesh's sampler (the way the reference code builds clouds);
- collision: the batched torch path, and the former planner path (from the repository's history), against the
  planner path on the same scene and configurations.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import former_module, machine, rate, write_section  # noqa: E402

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


def _planner_rates(checker, mixed: np.ndarray, free: np.ndarray) -> tuple[float, float, float, float]:
    """Configurations/s of a planner checker: random batch, free batch, one `is_valid` call each; edges/s."""
    return (
        rate(lambda: checker.valid_batch(mixed), len(mixed)),
        rate(lambda: checker.valid_batch(free), len(free)),
        rate(lambda: [checker.is_valid(q) for q in mixed[:2000]], 2000),
        rate(lambda: [checker.motion_valid(free[i], free[i + 1], 0.05) for i in range(200)], 200),
    )


def bench_collision(rng: np.random.Generator) -> tuple[list[str], float]:
    cub, cyl = objects_scene(rng, 20, 10)
    checker = PlannerCollisionChecker(cub, cyl, margin=0.005)
    former = former_module("lerobot_avoid_everything/collision/fast.py", FORMER_CHECKER, "former_fast")
    former_checker = former.PlannerCollisionChecker(cub, cyl, margin=0.005)
    qs = rng.uniform(C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER, (400_000, 7))
    valid = checker.valid_batch(qs)
    if not np.array_equal(valid, former_checker.valid_batch(qs)):
        raise AssertionError("the planner path's verdicts differ from the former path's")
    free = qs[valid][:100_000]
    mixed = qs[:100_000]
    rows = []
    fast_mixed, fast_free, single, edges = _planner_rates(checker, mixed, free)
    old_mixed, old_free, old_single, old_edges = _planner_rates(former_checker, mixed, free)
    B = 1000
    qt = torch.as_tensor(mixed[:B], dtype=torch.float32)  # the training / metrics dtype
    cubt = torch.as_tensor(cub)[None].expand(B, -1, -1)
    cylt = torch.as_tensor(cyl)[None].expand(B, -1, -1)
    with torch.no_grad():
        torch_rate = rate(lambda: scene_collision(qt, cubt, cylt, 0.005) | self_collision(qt), B)
    cases = [
        (f"batch of random configurations ({100 * valid.mean():.0f} % valid)", fast_mixed, old_mixed, ""),
        ("batch of collision-free configurations (no early exit)", fast_free, old_free, ""),
        ("one `is_valid` call per configuration (Python loop)", single, old_single, ""),
        ("`motion_valid` edges between free configurations (0.05 rad)", edges, old_edges, " edges/s"),
    ]
    for what, new, old, unit in cases:
        rows.append(
            f"| planner path, {what} | {new:,.0f}{unit} | {old:,.0f}{unit} | {new / old:.2f}x | {new / torch_rate:.0f}x |"
        )
    rows.append(f"| batched torch path (scene + self), B = {B}, float32, baseline | {torch_rate:,.0f} | – | – | 1x |")
    # The expert's scenes are shelves and boxes: large thin primitives, where the box test matters most.
    scene, _ = sample_scene_and_problems("cubby", rng, 1)
    cub, cyl = scene.arrays()
    checker = PlannerCollisionChecker(cub, cyl, margin=0.005)
    former_checker = former.PlannerCollisionChecker(cub, cyl, margin=0.005)
    valid = checker.valid_batch(qs)
    if not np.array_equal(valid, former_checker.valid_batch(qs)):
        raise AssertionError("the planner path's verdicts differ from the former path's (cubby)")
    free, mixed = qs[valid][:100_000], qs[:100_000]
    new, old = _planner_rates(checker, mixed, free), _planner_rates(former_checker, mixed, free)
    n_prims = int((np.abs(cub).sum(1) > 0).sum() + (np.abs(cyl).sum(1) > 0).sum())
    for what, a, b in zip(("random configurations", "collision-free configurations"), new[:2], old[:2], strict=True):
        rows.append(
            f"| planner path, a cubby scene ({n_prims} primitives), {what} | {a:,.0f} | {b:,.0f} | {a / b:.2f}x | – |"
        )
    return rows, float(valid.mean())


def main() -> None:
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    m = sphere_model()
    fk_rows = bench_fk(rng)
    sampling_rows = bench_sampling(rng)
    collision_rows, _ = bench_collision(rng)
    md = f"""## Foundation: kinematics, sampling, collision

Machine: {machine()}, measured on 1 thread. Command: `python benchmarks/bench_foundation.py`.

| forward kinematics | configurations/s | with backward | ratio |
|---|---|---|---|
{chr(10).join(fk_rows)}

| obstacle clouds (4,096 points, 20 primitives) | clouds/s | ratio |
|---|---|---|
{chr(10).join(sampling_rows)}

| collision, 30 primitives (20 boxes, 10 cylinders), {m.scene.num_spheres:,} scene spheres, {len(m.self_pairs):,} self pairs, 5 mm margin | configurations/s | former planner path ({FORMER_CHECKER}) | ratio to former | ratio to torch |
|---|---|---|---|---|
{chr(10).join(collision_rows)}

Both planner paths give the same verdict on all 400,000 random configurations, in both scenes (the benchmark
checks it). The former path is `collision/fast.py` at commit {FORMER_CHECKER}, imported from the repository's
history. The planner path tests per link its bounding sphere against each primitive's, then against the
primitive's axis-aligned box (which prunes the shelves and walls whose bounding spheres are large: the cubby
rows), then its SDF, then the link's clusters of about 16 scene spheres, then their spheres. Self-collision puts
each link's bound in the base frame once per configuration (the former path did it once per link pair, 39 times)
and tests a sphere against the other link's bound before its pairs. The goal of 1,000,000 configurations/s per
core is not reached. In the 30-primitive scene a free configuration costs about 0.35 µs of forward kinematics,
0.6 µs of self-collision and 1.1 µs of scene tests, mostly the 300 link-against-primitive bound tests. Tried and
dropped, no faster here: a four-lane SIMD version over configurations (numba's loop vectoriser leaves such short
lane loops scalar; its SLP vectoriser, which packs them, is off by default, `NUMBA_SLP_VECTORIZE`), a
vectorised any-primitive-near pass per link, and bounds around chains of links.
"""
    write_section("foundation", md)
    print(md)


if __name__ == "__main__":
    main()
