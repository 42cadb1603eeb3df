"""Scene geometry: boxes and cylinders as padded batched tensors, exact SDF, surface sampling, transforms."""

from lerobot_avoid_everything.geometry.sampling import primitive_areas, sample_scene_surface
from lerobot_avoid_everything.geometry.scene import (
    CUBOID_DIM,
    CYLINDER_DIM,
    Cuboid,
    Cylinder,
    check_scene,
    cuboid_mask,
    cylinder_mask,
    pack_scene,
    unpack_scene,
    validate_scene_arrays,
)
from lerobot_avoid_everything.geometry.sdf import cuboid_sdf, cylinder_sdf, scene_sdf
from lerobot_avoid_everything.geometry.transforms import (
    matrix_to_pose,
    matrix_to_quaternion,
    pose_to_matrix,
    quaternion_to_matrix,
)

__all__ = [
    "CUBOID_DIM",
    "CYLINDER_DIM",
    "Cuboid",
    "Cylinder",
    "check_scene",
    "cuboid_mask",
    "cuboid_sdf",
    "cylinder_mask",
    "cylinder_sdf",
    "matrix_to_pose",
    "matrix_to_quaternion",
    "pack_scene",
    "pose_to_matrix",
    "primitive_areas",
    "quaternion_to_matrix",
    "sample_scene_surface",
    "scene_sdf",
    "unpack_scene",
    "validate_scene_arrays",
]
