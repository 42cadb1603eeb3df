"""The planner checker's interface against points instead of primitives: an observed cloud or occupied voxels.

`OccupancyChecker` decides robot-versus-points with the scene sphere set (the one collision model of the
project) and self-collision with the self set. The OctoMap baseline checks plans against its voxels with it;
the goal rule (`task.choose_goal`) checks IK solutions against the obstacle cloud a depth camera saw, where
the true scene is unknown.
"""

from __future__ import annotations

import numpy as np


class OccupancyChecker:
    """The planner checker interface (`is_valid`, `valid_batch`, `motion_valid`) against occupied voxels:
    a configuration is valid when no scene-set sphere of the scene-checked links comes within half a voxel
    diagonal (plus `margin`) of an occupied voxel's centre (clusters first, as the planner's checker), and no
    self-collision sphere pair overlaps. `resolution=0` checks against the points themselves (a cloud)."""

    def __init__(self, voxel_centres: np.ndarray, resolution: float, margin: float = 0.0):
        from scipy.spatial import cKDTree

        from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker, _RobotArrays
        from lerobot_avoid_everything.robot.constants import GEOMETRY_LINKS, SCENE_COLLISION_LINKS

        self._voxels, self._resolution, self.margin = voxel_centres, resolution, float(margin)
        self._tree = cKDTree(np.asarray(voxel_centres, dtype=np.float64).reshape(-1, 3))
        self._robot = r = _RobotArrays.get()
        slack = 0.5 * np.sqrt(3) * resolution + margin
        # The scene set by clusters, as the planner's checker: a cluster's bound first, its spheres if it is near.
        link_of_cluster = np.repeat(np.arange(len(GEOMETRY_LINKS)), np.diff(r.link_clusters))
        scene_links = [GEOMETRY_LINKS.index(n) for n in SCENE_COLLISION_LINKS]
        keep = np.isin(link_of_cluster, scene_links)
        self._cluster_frames = r.frame_of_link[link_of_cluster[keep]]
        self._cluster_centres = r.clusters[keep, :3]
        self._cluster_reach = r.clusters[keep, 3] + slack
        self._members = [np.arange(int(a), int(b)) for a, b in r.clusters[keep, 4:6]]
        sizes = (r.clusters[:, 5] - r.clusters[:, 4]).astype(np.int64)
        self._sphere_frames = np.repeat(r.frame_of_link[link_of_cluster], sizes)  # per row of `r.scene`
        self._reach = r.scene[:, 3] + slack
        self._T = np.empty((len(r.kin_parent), 3, 4))
        # Self-collision only: the far-away box is never near the robot.
        far = np.array([[100.0, 100.0, 100.0, 1, 0, 0, 0, 0.1, 0.1, 0.1]])
        self._self = PlannerCollisionChecker(far, np.zeros((0, 9)), self_collision=True)

    def with_margin(self, margin: float) -> OccupancyChecker:
        """The same map at another margin (m)."""
        return OccupancyChecker(self._voxels, self._resolution, margin)

    def is_valid(self, q: np.ndarray) -> bool:
        from lerobot_avoid_everything.collision.fast import _fk

        q = np.ascontiguousarray(q, dtype=np.float64)
        if not self._self.is_valid(q):
            return False
        if self._tree.n == 0:
            return True
        r = self._robot
        _fk(q, r.kin_parent, r.kin_origin, r.kin_joint, self._T)
        T = self._T[self._cluster_frames]
        world = np.einsum("sij,sj->si", T[:, :, :3], self._cluster_centres) + T[:, :, 3]
        d, _ = self._tree.query(world, k=1, distance_upper_bound=float(self._cluster_reach.max()))
        near = np.flatnonzero(d <= self._cluster_reach)
        if len(near) == 0:
            return True
        spheres = np.concatenate([self._members[c] for c in near])
        T = self._T[self._sphere_frames[spheres]]
        world = np.einsum("sij,sj->si", T[:, :, :3], r.scene[spheres, :3]) + T[:, :, 3]
        d, _ = self._tree.query(world, k=1, distance_upper_bound=float(self._reach[spheres].max()))
        return bool((d > self._reach[spheres]).all())

    def valid_batch(self, qs: np.ndarray) -> np.ndarray:
        return np.array([self.is_valid(q) for q in qs], dtype=bool)

    def motion_valid(self, q0: np.ndarray, q1: np.ndarray, resolution: float = 0.01) -> bool:
        q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
        n = max(1, int(np.ceil(np.abs(q1 - q0).max() / resolution)))
        return all(self.is_valid(q0 + (q1 - q0) * (k / n)) for k in range(1, n + 1))
