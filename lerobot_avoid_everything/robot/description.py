"""The Panda's kinematic tree as data, and the URDF written from it.

This is the project's own description, written from the published Panda kinematics (Franka's modified-DH
parameters, expressed as URDF joint origins) with the gripper fixed open at 0.04 m per finger. Both the
pytorch-kinematics chain (`kinematics.py`) and the MuJoCo model (`mujoco_model.py`) are built from these
tables, so the two can be checked against each other. `assets/panda.urdf` is this module's output, shipped for
users of other tools; `python -m lerobot_avoid_everything.robot.description` rewrites it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from lerobot_avoid_everything.robot.constants import (
    EEF_FRAME,
    FINGER_OPENING,
    GRASPTARGET_FRAME,
    HAND_FROM_LINK8_YAW,
    JOINT_LIMITS_LOWER,
    JOINT_LIMITS_UPPER,
    RIGHT_GRIPPER_FROM_HAND_Z,
    VELOCITY_LIMITS,
)

ASSETS_DIR = Path(__file__).resolve().parent / "assets"
MESH_DIR = ASSETS_DIR / "meshes"
URDF_PATH = ASSETS_DIR / "panda.urdf"

_HALF_PI = math.pi / 2


@dataclass(frozen=True)
class Link:
    name: str
    collision_mesh: str | None = None  # file name under meshes/collision
    visual_mesh: str | None = None  # file name under meshes/visual (or collision when no visual exists)
    mesh_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # mesh orientation in the link frame


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    revolute: bool = False  # else fixed
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 0.0


LINKS: tuple[Link, ...] = (
    Link("panda_link0", "link0.obj", "collision/link0.obj"),
    Link("panda_link1", "link1.obj", "visual/link1.obj"),
    Link("panda_link2", "link2.obj", "visual/link2.obj"),
    Link("panda_link3", "link3.obj", "visual/link3.obj"),
    Link("panda_link4", "link4.obj", "visual/link4.obj"),
    Link("panda_link5", "link5.obj", "visual/link5.obj"),
    Link("panda_link6", "link6.obj", "visual/link6.obj"),
    Link("panda_link7", "link7.obj", "collision/link7.obj"),
    Link("panda_link8"),
    Link("panda_hand", "hand.obj", "visual/hand.obj"),
    Link("panda_leftfinger", "finger.obj", "visual/finger.obj"),
    Link("panda_rightfinger", "finger.obj", "visual/finger.obj", mesh_rpy=(0.0, 0.0, math.pi)),
    Link(GRASPTARGET_FRAME),
    Link(EEF_FRAME),
)

# (xyz, rpy) of each arm joint's origin in its parent frame: Franka's modified DH (a, d, alpha) rewritten.
_ARM_ORIGINS = (
    ((0.0, 0.0, 0.333), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (-_HALF_PI, 0.0, 0.0)),
    ((0.0, -0.316, 0.0), (_HALF_PI, 0.0, 0.0)),
    ((0.0825, 0.0, 0.0), (_HALF_PI, 0.0, 0.0)),
    ((-0.0825, 0.384, 0.0), (-_HALF_PI, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (_HALF_PI, 0.0, 0.0)),
    ((0.088, 0.0, 0.0), (_HALF_PI, 0.0, 0.0)),
)

JOINTS: tuple[Joint, ...] = (
    *(
        Joint(
            f"panda_joint{i + 1}",
            f"panda_link{i}",
            f"panda_link{i + 1}",
            xyz,
            rpy,
            revolute=True,
            lower=float(JOINT_LIMITS_LOWER[i]),
            upper=float(JOINT_LIMITS_UPPER[i]),
            velocity=float(VELOCITY_LIMITS[i]),
        )
        for i, (xyz, rpy) in enumerate(_ARM_ORIGINS)
    ),
    Joint("panda_joint8", "panda_link7", "panda_link8", (0.0, 0.0, 0.107), (0.0, 0.0, 0.0)),
    Joint("panda_hand_joint", "panda_link8", "panda_hand", (0.0, 0.0, 0.0), (0.0, 0.0, HAND_FROM_LINK8_YAW)),
    # Fingers fixed open: the finger joints of the real hand are prismatic along ±y of the hand at z 0.0584.
    Joint("panda_finger_joint1", "panda_hand", "panda_leftfinger", (0.0, FINGER_OPENING, 0.0584), (0.0, 0.0, 0.0)),
    Joint("panda_finger_joint2", "panda_hand", "panda_rightfinger", (0.0, -FINGER_OPENING, 0.0584), (0.0, 0.0, 0.0)),
    Joint("panda_grasptarget_hand", "panda_hand", GRASPTARGET_FRAME, (0.0, 0.0, 0.105), (0.0, 0.0, 0.0)),
    Joint(
        "right_gripper_joint",
        "panda_hand",
        EEF_FRAME,
        (0.0, 0.0, RIGHT_GRIPPER_FROM_HAND_Z),
        (0.0, 0.0, math.pi),
    ),
)

LINK_BY_NAME = {link.name: link for link in LINKS}
FRAME_NAMES: tuple[str, ...] = tuple(link.name for link in LINKS)


def parent_chain(frame: str) -> list[Joint]:
    """Joints from the base to `frame`, base first."""
    by_child = {j.child: j for j in JOINTS}
    if frame not in LINK_BY_NAME:
        raise ValueError(f"unknown frame {frame!r}; known frames: {', '.join(FRAME_NAMES)}")
    chain = []
    while frame in by_child:
        joint = by_child[frame]
        chain.append(joint)
        frame = joint.parent
    return chain[::-1]


def _fmt(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.12g}" for v in values)


def urdf_text(mesh_prefix: str = "meshes/") -> str:
    """The URDF of the description; mesh paths are relative to the URDF's folder unless a prefix is given."""
    out = ['<?xml version="1.0"?>', "<!-- Written by lerobot_avoid_everything.robot.description. -->"]
    out.append('<robot name="panda">')
    for link in LINKS:
        if link.collision_mesh is None:
            out.append(f'  <link name="{link.name}"/>')
            continue
        origin = f'<origin xyz="0 0 0" rpy="{_fmt(link.mesh_rpy)}"/>'
        out += [
            f'  <link name="{link.name}">',
            f'    <visual>{origin}<geometry><mesh filename="{mesh_prefix}{link.visual_mesh}"/></geometry></visual>',
            f"    <collision>{origin}<geometry>"
            f'<mesh filename="{mesh_prefix}collision/{link.collision_mesh}"/></geometry></collision>',
            "  </link>",
        ]
    for j in JOINTS:
        kind = "revolute" if j.revolute else "fixed"
        out += [
            f'  <joint name="{j.name}" type="{kind}">',
            f'    <parent link="{j.parent}"/>',
            f'    <child link="{j.child}"/>',
            f'    <origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/>',
        ]
        if j.revolute:
            out += [
                '    <axis xyz="0 0 1"/>',
                f'    <limit lower="{j.lower:.12g}" upper="{j.upper:.12g}" effort="87" velocity="{j.velocity:.12g}"/>',
            ]
        out.append("  </joint>")
    out.append("</robot>")
    return "\n".join(out) + "\n"


def main() -> None:
    URDF_PATH.write_text(urdf_text())
    print(f"wrote {URDF_PATH}")


if __name__ == "__main__":
    main()
