"""Validate the sphere model against MuJoCo's mesh contacts on random cluttered scenes.

`python -m lerobot_avoid_everything.collision.mujoco_validation` prints a JSON report. For each random scene
(boxes and cylinders around the robot), the project's MuJoCo Panda is compiled with the scene and random
configurations inside the joint limits are judged twice: by the sphere model (`collision.batched`) and by
MuJoCo's contacts between the collision meshes and the obstacles (penetration, contact distance < 0). A false
negative is a configuration MuJoCo finds penetrating that the spheres call free; its depth is the deepest
MuJoCo contact. MuJoCo collides meshes by their convex hulls, so its verdict is itself slightly conservative.
`MeshCollisions` is that mesh verdict for one scene, as the env and the metrics use it.
"""

from __future__ import annotations

import argparse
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


def mujoco_penetration(model, data, q: np.ndarray) -> float:
    """Deepest obstacle penetration (m, >= 0) of the scene-checked links at `q`; 0 when nothing touches."""
    import mujoco

    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    if data.ncon == 0:
        return 0.0
    base = model.body(C.BASE_FRAME).id
    contacts = data.contact[: data.ncon]
    on_base = (model.geom_bodyid[contacts.geom1] == base) | (model.geom_bodyid[contacts.geom2] == base)
    dist = contacts.dist[~on_base]
    return float(max(0.0, -dist.min())) if len(dist) else 0.0


class MeshCollisions:
    """MuJoCo contacts between the scene-checked links' collision meshes and the obstacles of one scene."""

    def __init__(self, cuboids: np.ndarray, cylinders: np.ndarray):
        import mujoco

        from lerobot_avoid_everything.robot.mujoco_model import add_obstacles, panda_spec

        spec = panda_spec(visual=False)
        add_obstacles(spec, cuboids, cylinders)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)

    def penetration(self, q: np.ndarray) -> float:
        """Deepest penetration (m, >= 0) at `q`; 0 when no link mesh touches an obstacle."""
        return mujoco_penetration(self.model, self.data, q)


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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--configs-per-scene", type=int, default=250)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(json.dumps(validate(args.scenes, args.configs_per_scene, args.seed), indent=2))


if __name__ == "__main__":
    main()
