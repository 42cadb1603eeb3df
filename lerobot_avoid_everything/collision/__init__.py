"""Robot-versus-scene and self-collision of the sphere model.

`batched`: torch, `(B, 7)` against batched scenes, differentiable, for losses and metrics.
`fast`: numba, one scene, single configurations, batches and edges, for planners (`PlannerCollisionChecker`).
`guard`: the run-time guard, a policy's next configuration moved out of what it observes (numba, one configuration).
`mujoco_validation`: agreement of the sphere model with MuJoCo's mesh contacts.
"""

from lerobot_avoid_everything.collision.batched import (
    scene_clearance,
    scene_collision,
    self_clearance,
    self_collision,
    sphere_clearances,
)

__all__ = ["scene_clearance", "scene_collision", "self_clearance", "self_collision", "sphere_clearances"]
