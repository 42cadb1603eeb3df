"""Read the collision geometry of any URDF into one trimesh per link, in that link's frame.

Shared by the offline tools that turn meshes into data (surface samples, collision spheres); the run-time
code never loads meshes. Works for other robots too: mesh, box, cylinder and sphere collision elements, with
their origins and mesh scales.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) as a 3x3 rotation matrix."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def pose_matrix(xyz, rpy) -> np.ndarray:
    """4x4 transform of a URDF origin: translate by `xyz`, then rotate by roll-pitch-yaw `rpy`."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(tuple(rpy))
    T[:3, 3] = xyz
    return T


def origin_matrix(element: ET.Element | None) -> np.ndarray:
    """The 4x4 transform of a URDF `<origin xyz rpy>` element (identity when absent)."""
    if element is None:
        return np.eye(4)
    xyz = [float(v) for v in element.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in element.get("rpy", "0 0 0").split()]
    return pose_matrix(xyz, rpy)


def load_mesh(path: Path):
    """A mesh file as one welded trimesh (OBJ seams split vertices; welding restores closed surfaces)."""
    import trimesh

    loaded = trimesh.load(path, force="mesh")
    mesh = trimesh.Trimesh(loaded.vertices, loaded.faces, process=True)
    mesh.merge_vertices(digits_vertex=6)
    return mesh


def collision_meshes(urdf_path: str | Path) -> dict[str, object]:
    """`{link name: trimesh in the link frame}` for every link with collision geometry, in URDF order."""
    import trimesh

    urdf_path = Path(urdf_path)
    root = ET.parse(urdf_path).getroot()
    out: dict[str, trimesh.Trimesh] = {}
    for link in root.findall("link"):
        parts = []
        for col in link.findall("collision"):
            geom = col.find("geometry")
            if geom is None or len(geom) == 0:
                raise ValueError(f"{urdf_path}: link {link.get('name')!r} has a <collision> without geometry")
            shape = geom[0]
            if shape.tag == "mesh":
                filename = shape.get("filename", "")
                if filename.startswith("package://"):
                    raise ValueError(f"{urdf_path}: mesh {filename!r} uses package://; rewrite it relative to the URDF")
                mesh = load_mesh(urdf_path.parent / filename.removeprefix("file://"))
                scale = [float(v) for v in shape.get("scale", "1 1 1").split()]
                mesh.apply_scale(scale)
            elif shape.tag == "box":
                mesh = trimesh.creation.box(extents=[float(v) for v in shape.get("size").split()])
            elif shape.tag == "cylinder":
                mesh = trimesh.creation.cylinder(radius=float(shape.get("radius")), height=float(shape.get("length")))
            elif shape.tag == "sphere":
                mesh = trimesh.creation.icosphere(subdivisions=3, radius=float(shape.get("radius")))
            else:
                raise ValueError(f"{urdf_path}: unsupported collision geometry <{shape.tag}>")
            mesh.apply_transform(origin_matrix(col.find("origin")))
            parts.append(mesh)
        if parts:
            out[link.get("name")] = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
    return out


def sample_surface(mesh, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted random surface samples `(count, 3)` and their outward face normals, reproducibly."""
    import trimesh

    points, face_index = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(points), np.asarray(mesh.face_normals[face_index])
