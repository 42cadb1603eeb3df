"""The Panda as a MuJoCo model, built with MjSpec from the same description tables as the URDF.

MuJoCo is optional for the package (it is imported here, not at package import). The simulator (sim/) adds
actuators, cameras and physics settings on top of `panda_spec()`; the collision validation uses it as is.
Robot collision geoms are in `ROBOT_COLLISION_GROUP` and collide only with obstacles (contype/conaffinity),
visual geoms never collide.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lerobot_avoid_everything.robot.constants import EEF_FRAME, GRASPTARGET_FRAME
from lerobot_avoid_everything.robot.description import JOINTS, LINKS, MESH_DIR
from lerobot_avoid_everything.robot.urdf_meshes import rpy_matrix

ROBOT_COLLISION_GROUP = 3
VISUAL_GROUP = 2
OBSTACLE_GROUP = 0
_ROBOT_BIT, _OBSTACLE_BIT = 1, 2
_FRAME_SITES = (GRASPTARGET_FRAME, EEF_FRAME)


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError("the MuJoCo model needs `mujoco` (pip install mujoco)") from exc
    return mujoco


def rpy_to_quat(rpy: Sequence[float]) -> np.ndarray:
    mujoco = _mujoco()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rpy_matrix(tuple(rpy)).reshape(-1))
    return quat


def panda_spec(visual: bool = True):
    """An `mujoco.MjSpec` of the Panda with the gripper fixed open; bodies named after the URDF links.

    `right_gripper` and `panda_grasptarget` are sites on the hand. Joint ranges are the project's limits.
    """
    mujoco = _mujoco()
    spec = mujoco.MjSpec()
    spec.modelname = "panda"
    spec.compiler.degree = False
    meshes_added = set()

    def mesh_name(kind: str, file: str) -> str:
        name = f"{kind}_{file.replace('/', '_').removesuffix('.obj')}"
        if name not in meshes_added:
            mesh = spec.add_mesh()
            mesh.name = name
            mesh.file = str(MESH_DIR / (f"collision/{file}" if kind == "col" else file))
            meshes_added.add(name)
        return name

    bodies = {"panda_link0": spec.worldbody.add_body(name="panda_link0")}
    by_child = {j.child: j for j in JOINTS}
    for link in LINKS:
        if link.name in _FRAME_SITES:
            continue
        if link.name != "panda_link0":
            j = by_child[link.name]
            body = bodies[j.parent].add_body(name=link.name, pos=list(j.xyz), quat=list(rpy_to_quat(j.rpy)))
            if j.revolute:
                body.add_joint(
                    name=j.name,
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=[0, 0, 1],
                    range=[j.lower, j.upper],
                    limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                )
            bodies[link.name] = body
        body = bodies[link.name]
        if link.collision_mesh is None:
            continue
        quat = list(rpy_to_quat(link.mesh_rpy))
        body.add_geom(
            name=f"{link.name}_collision",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh_name("col", link.collision_mesh),
            quat=quat,
            group=ROBOT_COLLISION_GROUP,
            contype=_ROBOT_BIT,
            conaffinity=_OBSTACLE_BIT,
            rgba=[0.9, 0.4, 0.1, 0.5],
        )
        if visual:
            body.add_geom(
                name=f"{link.name}_visual",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh_name("vis", link.visual_mesh),
                quat=quat,
                group=VISUAL_GROUP,
                contype=0,
                conaffinity=0,
                mass=0,
                density=0,
                rgba=[0.95, 0.95, 0.95, 1.0],
            )
    for name in _FRAME_SITES:
        j = by_child[name]
        bodies[j.parent].add_site(name=name, pos=list(j.xyz), quat=list(rpy_to_quat(j.rpy)))
    return spec


def add_obstacles(spec, cuboids: np.ndarray, cylinders: np.ndarray, prefix: str = "obstacle") -> list[str]:
    """Add a scene's non-padding rows to `spec.worldbody` as static geoms; returns their names."""
    mujoco = _mujoco()
    names = []
    for i, row in enumerate(np.asarray(cuboids, dtype=np.float64)):
        if not row.any():
            continue
        name = f"{prefix}_cuboid{i}"
        spec.worldbody.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=row[:3],
            quat=row[3:7],
            size=0.5 * row[7:10],
            group=OBSTACLE_GROUP,
            contype=_OBSTACLE_BIT,
            conaffinity=_ROBOT_BIT,
            rgba=[0.6, 0.6, 0.7, 1],
        )
        names.append(name)
    for i, row in enumerate(np.asarray(cylinders, dtype=np.float64)):
        if not row.any():
            continue
        name = f"{prefix}_cylinder{i}"
        spec.worldbody.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            pos=row[:3],
            quat=row[3:7],
            size=[row[7], 0.5 * row[8], 0.0],
            group=OBSTACLE_GROUP,
            contype=_OBSTACLE_BIT,
            conaffinity=_ROBOT_BIT,
            rgba=[0.6, 0.7, 0.6, 1],
        )
        names.append(name)
    return names
