"""Judge the sphere model by MuJoCo's mesh contacts: random clutter, near-contact configurations, tight grasps.

`python -m lerobot_avoid_everything.collision.mujoco_validation` prints a JSON report:

- `random_clutter` (`validate`): random configurations inside the joint limits in random scenes of boxes and
  cylinders, judged by the scene set (`collision.batched`) and by MuJoCo's contacts between the collision meshes
  and the obstacles; a false negative is a configuration MuJoCo finds penetrating that the spheres call free.
- `near_contact` and `tight_grasps` (`validate_models`): the shipped scene set beside the former 60-sphere model,
  at zero margin, on configurations whose signed mesh distance lies from 1 cm inside to 2 cm away from an
  obstacle (`near_contact_set`) and on the grasps of `collision.tight_grasps`: the share accepted of those at
  least 5 mm clear, and the number accepted while penetrating by more than 1 mm.

MuJoCo collides meshes by their convex hulls (the scene set is fitted to them). `MeshCollisions` is the mesh
verdict for one scene, as the env and the metrics use it, and its signed `clearance`.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from lerobot_avoid_everything.collision.batched import scene_clearance
from lerobot_avoid_everything.geometry.scene import Cuboid, Cylinder, pack_scene
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.constants import JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER


def _random_quaternion(rng: np.random.Generator) -> tuple[float, ...]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(float(v) for v in (q if q[0] >= 0 else -q))


def random_clutter(
    rng: np.random.Generator, num_cuboids: int = 10, num_cylinders: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """A scene of boxes and cylinders (5–30 cm, random orientation) in the arm's reach, away from its base."""

    def centre() -> np.ndarray:
        while True:
            c = rng.uniform([-0.9, -0.9, -0.1], [0.9, 0.9, 1.1])
            if np.linalg.norm(c[:2]) > 0.2:  # the base column would collide at every configuration
                return c

    cuboids = [Cuboid(centre(), rng.uniform(0.05, 0.3, 3), _random_quaternion(rng)) for _ in range(num_cuboids)]
    cylinders = [
        Cylinder(centre(), float(rng.uniform(0.03, 0.15)), float(rng.uniform(0.05, 0.35)), _random_quaternion(rng))
        for _ in range(num_cylinders)
    ]
    return pack_scene(cuboids, cylinders)


def _robot_obstacle_distances(model, data, q: np.ndarray) -> np.ndarray:
    """Signed distances (m) of the contacts between scene-checked links and obstacles at `q` (base excluded)."""
    import mujoco

    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    if data.ncon == 0:
        return np.zeros(0)
    base = model.body(C.BASE_FRAME).id
    contacts = data.contact[: data.ncon]
    on_base = (model.geom_bodyid[contacts.geom1] == base) | (model.geom_bodyid[contacts.geom2] == base)
    return np.asarray(contacts.dist[~on_base])


def mujoco_penetration(model, data, q: np.ndarray) -> float:
    """Deepest obstacle penetration (m, >= 0) of the scene-checked links at `q`; 0 when nothing touches."""
    dist = _robot_obstacle_distances(model, data, q)
    return float(max(0.0, -dist.min())) if len(dist) else 0.0


class MeshCollisions:
    """MuJoCo contacts between the scene-checked links' collision meshes (convex hulls) and the obstacles.

    `reach` (m): obstacles report contacts up to this far away, so `clearance` can measure gaps below it.
    """

    def __init__(self, cuboids: np.ndarray, cylinders: np.ndarray, reach: float = 0.0):
        import mujoco

        from lerobot_avoid_everything.robot.mujoco_model import add_obstacles, panda_spec

        spec = panda_spec(visual=False)
        names = add_obstacles(spec, cuboids, cylinders)
        self.model = spec.compile()
        self.reach = float(reach)
        for name in names:
            self.model.geom_margin[self.model.geom(name).id] = self.reach
        self.data = mujoco.MjData(self.model)

    def penetration(self, q: np.ndarray) -> float:
        """Deepest penetration (m, >= 0) at `q`; 0 when no link mesh touches an obstacle."""
        return mujoco_penetration(self.model, self.data, q)

    def clearance(self, q: np.ndarray) -> float:
        """Signed distance (m) from the robot's meshes to the nearest obstacle at `q`, negative when penetrating;
        `reach` when nothing is closer than that."""
        dist = _robot_obstacle_distances(self.model, self.data, q)
        return float(min(dist.min(), self.reach)) if len(dist) else self.reach


def _verdicts(cuboids: np.ndarray, cylinders: np.ndarray, qs: np.ndarray, scene_spheres=None) -> np.ndarray:
    """True where a sphere set (default: the shipped scene set) accepts `qs` against the scene at zero margin."""
    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker

    checker = PlannerCollisionChecker(cuboids, cylinders, self_collision=False, scene_spheres=scene_spheres)
    return checker.valid_batch(qs)


def near_contact_set(
    target: int, seed: int = 0, band: tuple[float, float] = (-0.01, 0.02), configs_per_scene: int = 2000
) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray, np.ndarray]:
    """At least `target` configurations whose mesh clearance lies in `band` (m: from 1 cm inside an obstacle to
    2 cm away), in random clutter: `(scenes, scene index (N,), q (N, 7), clearance (N,))`."""
    rng = np.random.default_rng(seed)
    scenes, index, qs, clearance = [], [], [], []
    count = 0
    while count < target:
        cub, cyl = random_clutter(rng)
        mesh = MeshCollisions(cub, cyl, reach=band[1])
        q = rng.uniform(JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER, (configs_per_scene, 7))
        d = np.array([mesh.clearance(x) for x in q])
        keep = (d >= band[0]) & (d < band[1])
        scenes.append((cub, cyl))
        index.append(np.full(keep.sum(), len(scenes) - 1))
        qs.append(q[keep])
        clearance.append(d[keep])
        count += int(keep.sum())
    return scenes, np.concatenate(index), np.concatenate(qs), np.concatenate(clearance)


def _model_figures(accepted: np.ndarray, clearance: np.ndarray) -> dict:
    free = clearance >= 0.005
    deep = clearance < -0.001
    return {
        "free_5mm": int(free.sum()),
        "accepted_of_free_5mm": float(accepted[free].mean()) if free.any() else float("nan"),
        "penetrating_1mm": int(deep.sum()),
        "accepted_while_penetrating_1mm": int((accepted & deep).sum()),
        "missed_depth_mm_max": float(-clearance[accepted & (clearance < 0)].min() * 1e3)
        if (accepted & (clearance < 0)).any()
        else 0.0,
    }


def validate_models(near_contact: int = 100_000, tight_grasps: int = 300, seed: int = 0) -> dict:
    """The shipped scene set beside the former model (the 60-sphere self set used for the scene) on two sets:
    near-contact configurations in random clutter and the tight-grasp set (`collision.tight_grasps`)."""
    from lerobot_avoid_everything.collision.tight_grasps import tight_grasp_set
    from lerobot_avoid_everything.robot.spheres import sphere_model

    models = {"scene set (shipped)": None, "former 60 spheres": sphere_model().self_set}
    scenes, index, qs, clearance = near_contact_set(near_contact, seed)
    report: dict = {"near_contact": {"configurations": int(len(qs)), "scenes": len(scenes), "seed": seed}}
    for name, spheres in models.items():
        accepted = np.zeros(len(qs), dtype=bool)
        for k, (cub, cyl) in enumerate(scenes):
            rows = index == k
            accepted[rows] = _verdicts(cub, cyl, qs[rows], spheres)
        report["near_contact"][name] = _model_figures(accepted, clearance)
    cases = tight_grasp_set(tight_grasps, seed)
    report["tight_grasps"] = {"cases": len(cases), "seed": seed}
    gaps = np.array([c.clearance for c in cases])
    for name, spheres in models.items():
        accepted = np.array([_verdicts(c.cuboids, c.cylinders, c.q[None], spheres)[0] for c in cases])
        per_kind = {
            kind: float(accepted[[c.kind == kind for c in cases]].mean()) for kind in sorted({c.kind for c in cases})
        }
        report["tight_grasps"][name] = {
            **_model_figures(accepted, gaps),
            "accepted_by_kind": per_kind,
            "accepted_gap_5_7mm": float(accepted[gaps < 0.007].mean()) if (gaps < 0.007).any() else float("nan"),
        }
    return report


def validate(num_scenes: int = 20, configs_per_scene: int = 250, seed: int = 0) -> dict:
    """Compare sphere and MuJoCo verdicts; returns counts, rates and the false negatives' depths (mm)."""
    rng = np.random.default_rng(seed)
    sphere_hit, mj_hit, mj_depth = [], [], []
    for _ in range(num_scenes):
        cub, cyl = random_clutter(rng)
        mesh = MeshCollisions(cub, cyl)
        qs = rng.uniform(JOINT_LIMITS_LOWER, JOINT_LIMITS_UPPER, (configs_per_scene, 7))
        n = len(qs)
        clearance = scene_clearance(
            torch.as_tensor(qs),
            torch.as_tensor(cub, dtype=torch.float64)[None].expand(n, -1, -1),
            torch.as_tensor(cyl, dtype=torch.float64)[None].expand(n, -1, -1),
        )
        sphere_hit.append((clearance < 0).numpy())
        depth = np.array([mesh.penetration(q) for q in qs])
        mj_depth.append(depth)
        mj_hit.append(depth > 0)
    s = np.concatenate(sphere_hit)
    m = np.concatenate(mj_hit)
    depth = np.concatenate(mj_depth)
    fn = m & ~s
    fp = s & ~m
    return {
        "configurations": int(len(s)),
        "scenes": num_scenes,
        "seed": seed,
        "mujoco_collision_rate": float(m.mean()),
        "sphere_collision_rate": float(s.mean()),
        "agreement": float((s == m).mean()),
        "false_negative_rate": float(fn.mean()),
        "false_negatives": int(fn.sum()),
        "false_negative_depth_mm_max": float(depth[fn].max() * 1e3) if fn.any() else 0.0,
        "false_negative_depth_mm_mean": float(depth[fn].mean() * 1e3) if fn.any() else 0.0,
        "false_positive_rate": float(fp.mean()),
        "recall_of_mujoco_collisions": float((s & m).sum() / max(m.sum(), 1)),
    }


def main(argv: list[str] | None = None) -> None:
    from lerobot_avoid_everything._cli import ArgumentParser, check_at_least, error_text

    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20, help="random clutter: scenes")
    parser.add_argument("--configs-per-scene", type=int, default=250, help="random clutter: configurations each")
    parser.add_argument("--near-contact", type=int, default=100_000, help="near-contact configurations")
    parser.add_argument("--tight-grasps", type=int, default=300, help="tight-grasp cases")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        check_at_least({"--scenes": args.scenes, "--configs-per-scene": args.configs_per_scene}, 1)
        check_at_least(
            {"--near-contact": args.near_contact, "--tight-grasps": args.tight_grasps, "--seed": args.seed}, 0
        )
    except ValueError as exc:
        parser.error(error_text(exc).replace("`", ""))
    report = {
        "random_clutter": validate(args.scenes, args.configs_per_scene, args.seed),
        **validate_models(args.near_contact, args.tight_grasps, args.seed),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
