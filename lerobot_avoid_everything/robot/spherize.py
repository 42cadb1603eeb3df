"""Fit the robot's two sphere sets to its collision meshes, for any URDF.

`python -m lerobot_avoid_everything.robot.spherize` refits the Panda's `assets/collision_spheres.json`;
`--urdf other_arm.urdf --reference-q ... --out spheres.json` fits another robot (see `--help`).

The scene set (`fit_scene_set`) decides every robot-versus-obstacle question. It is fitted to the convex hull of
each moving link's mesh (MuJoCo, the judge of the metrics, collides meshes by their hulls) with a hard bound on
protrusion: a centre c inside a convex hull lies depth(c) = min over facets (b - n·c) from its surface, so a
sphere of radius depth(c) + τ stays within τ of the hull. Candidates are marched in along the inward normal
from spread-out surface samples, a lazy greedy set cover picks them until every sample is inside a sphere
(another round from the samples left uncovered, if any), and every radius then grows by the worst miss measured
on a fresh, denser sample (plus a small guard), so the union covers the surface to well under a millimetre while
protruding at most τ + that growth. The root link is fixed to the world and gets none.

The self set (`fit_robot`) is a small conservative set for self-collision only, where a few spheres per link
keep the pair list short. Per link: sample the mesh surface densely; candidate centres lie inside the mesh,
marched in along the inward normal from spread-out surface points; a candidate of depth d gets radius d + τ, so
no sphere pokes out of the surface by much more than τ; a greedy set cover picks candidates until every surface
sample is inside some sphere, then each radius shrinks to the farthest sample it alone is responsible for. τ is
shared by all links and bisected until the whole robot needs at most `--max-self-spheres` spheres.

For both sets, coverage is then measured on a fresh, denser sample, and the worst protrusion of the union beyond
the mesh (the hull, for the scene set) on the spheres' own surfaces.

Self-collision pairs: self-set sphere pairs on links that are neither rigidly attached nor joined by one joint,
minus pairs that already touch at the reference configuration (which the real robot reaches without collision).
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_FIT_SAMPLES = 3000
_EVAL_SAMPLES = 20000
_CANDIDATE_SEEDS = 400
_DEPTHS = np.linspace(0.002, 0.12, 40)


@dataclass
class LinkFit:
    centers: np.ndarray  # (S, 3) in the link frame
    radii: np.ndarray  # (S,)


def _candidates(points: np.ndarray, normals: np.ndarray, tree) -> tuple[np.ndarray, np.ndarray]:
    import fpsample

    seeds = fpsample.fps_sampling(points, min(_CANDIDATE_SEEDS, len(points)), start_idx=0)
    centers = (points[seeds, None, :] - normals[seeds, None, :] * _DEPTHS[None, :, None]).reshape(-1, 3)
    depth, nearest = tree.query(centers)
    inside = np.einsum("ij,ij->i", centers - points[nearest], normals[nearest]) < 0
    return centers[inside], depth[inside]


def _greedy_cover(dist: np.ndarray, radii: np.ndarray, fraction: float) -> list[int]:
    cover = dist <= radii[:, None]
    uncovered = np.ones(dist.shape[1], dtype=bool)
    chosen: list[int] = []
    while uncovered.mean() > 1.0 - fraction:
        gains = cover[:, uncovered].sum(axis=1)
        best = int(np.argmax(gains))
        if gains[best] == 0:
            break
        chosen.append(best)
        uncovered &= ~cover[best]
    return chosen


def _tighten(centers: np.ndarray, radii: np.ndarray, points: np.ndarray) -> LinkFit:
    # Each sample goes to the sphere it sits deepest in; a sphere then needs only reach its own samples.
    d = np.linalg.norm(points[None] - centers[:, None], axis=-1)
    owner = np.argmin(d - radii[:, None], axis=0)
    keep, new_r = [], []
    for s in range(len(centers)):
        mine = owner == s
        if mine.any():
            keep.append(s)
            new_r.append(d[s, mine].max())
    return LinkFit(centers[keep], np.asarray(new_r))


@dataclass
class _LinkProblem:
    points: np.ndarray  # (P, 3) fitting samples
    depth: np.ndarray  # (C,) candidate depth below the surface
    centers: np.ndarray  # (C, 3) candidate centres
    dist: np.ndarray  # (C, P) candidate-to-sample distances

    @classmethod
    def build(cls, mesh, seed: int) -> _LinkProblem:
        from scipy.spatial import cKDTree

        from lerobot_avoid_everything.robot.urdf_meshes import sample_surface

        points, normals = sample_surface(mesh, _FIT_SAMPLES, seed)
        centers, depth = _candidates(points, normals, cKDTree(points))
        dist = np.linalg.norm(centers[:, None] - points[None], axis=-1).astype(np.float32)
        return cls(points, depth, centers, dist)

    def fit(self, tau: float, fraction: float) -> LinkFit:
        """Spheres with protrusion about `tau` chosen to cover `fraction` of the samples, then grown to cover all."""
        radii = self.depth + tau
        chosen = _greedy_cover(self.dist, radii, fraction)
        return _tighten(self.centers[chosen], radii[chosen], self.points)


def fit_robot(
    meshes: dict, max_spheres: int, seed: int = 0, fraction: float = 0.95, iterations: int = 14
) -> tuple[dict, float]:
    """Bisect the shared protrusion budget τ (m) so the robot needs at most `max_spheres` spheres."""
    problems = {name: _LinkProblem.build(mesh, seed + k) for k, (name, mesh) in enumerate(meshes.items())}
    lo, hi = 0.001, 0.15
    best: tuple[dict, float] | None = None
    for _ in range(iterations):
        tau = math.sqrt(lo * hi)
        fits = {name: problem.fit(tau, fraction) for name, problem in problems.items()}
        if sum(len(f.radii) for f in fits.values()) <= max_spheres:
            best, hi = (fits, tau), tau
        else:
            lo = tau
    if best is None:
        raise RuntimeError(f"could not cover the meshes with {max_spheres} spheres; raise --max-spheres")
    return best


_SCENE_SPACING = 0.002  # m between fitting samples
_SCENE_DEPTHS = np.geomspace(0.0015, 0.15, 24)
_SCENE_SEEDS = 600
_SCENE_CHECK_SAMPLES = 100_000
_SCENE_GUARD = 0.0002  # m added to the measured worst miss


def _facet_planes(hull) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals `(F, 3)` and offsets `(F,)` of a convex hull: inside is n·x <= b."""
    n = np.asarray(hull.face_normals)
    return n, np.einsum("ij,ij->i", n, hull.vertices[hull.faces[:, 0]])


def _lazy_greedy_cover(sets: list, uncovered: np.ndarray) -> list[int]:
    """Indices of `sets` (sample index lists) chosen greedily until no set covers a new sample; updates
    `uncovered` in place. Gains only fall as samples get covered, so a stale heap entry is an upper bound."""
    import heapq

    arrays = [np.asarray(s, dtype=np.int64) for s in sets]
    heap = [(-int(uncovered[a].sum()), k) for k, a in enumerate(arrays)]
    heapq.heapify(heap)
    chosen = []
    while heap:
        _, k = heapq.heappop(heap)
        gain = int(uncovered[arrays[k]].sum())
        if gain == 0:
            continue
        if heap and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, k))
            continue
        chosen.append(k)
        uncovered[arrays[k]] = False
    return chosen


def fit_convex_link(hull, protrusion: float, seed: int) -> tuple[LinkFit, float]:
    """Spheres covering a convex hull's surface, each within `protrusion` (m) of the hull before the final
    growth; returns the fit and that growth (m)."""
    import fpsample
    from scipy.spatial import cKDTree

    from lerobot_avoid_everything.robot.urdf_meshes import sample_surface

    normals, offsets = _facet_planes(hull)
    count = int(np.clip(hull.area / _SCENE_SPACING**2, 2000, 40000))
    points, point_normals = sample_surface(hull, count, seed)
    tree = cKDTree(points)
    uncovered = np.ones(count, dtype=bool)
    centers, radii = [], []
    while uncovered.any():
        left = np.flatnonzero(uncovered)
        seeds = (
            left[fpsample.fps_sampling(points[left], min(_SCENE_SEEDS, len(left)), start_idx=0)]
            if len(left) > 1
            else left
        )
        cand = (points[seeds, None] - point_normals[seeds, None] * _SCENE_DEPTHS[None, :, None]).reshape(-1, 3)
        depth = (offsets[None] - cand @ normals.T).min(axis=1)
        inside = depth > 0
        cand, r = cand[inside], depth[inside] + protrusion
        chosen = _lazy_greedy_cover(tree.query_ball_point(cand, r), uncovered)
        if not chosen:
            raise RuntimeError("no candidate sphere covers the remaining samples; the hull may be degenerate")
        centers.append(cand[chosen])
        radii.append(r[chosen])
    fit = LinkFit(np.concatenate(centers), np.concatenate(radii))
    check, _ = sample_surface(hull, _SCENE_CHECK_SAMPLES, seed + 104729)
    growth = max(_worst_miss(check, fit), 0.0) + _SCENE_GUARD
    return LinkFit(fit.centers, fit.radii + growth), growth


def _excess(points: np.ndarray, fit: LinkFit, chunk: int = 2048) -> np.ndarray:
    """Per point, its distance (m) outside the union of the spheres (negative inside), in chunks."""
    return np.concatenate(
        [
            (np.linalg.norm(points[s : s + chunk, None] - fit.centers[None], axis=-1) - fit.radii).min(axis=1)
            for s in range(0, len(points), chunk)
        ]
    )


def _worst_miss(points: np.ndarray, fit: LinkFit) -> float:
    """Largest distance (m) from a point to the union of the spheres (negative: all inside)."""
    return float(_excess(points, fit).max())


def fit_scene_set(meshes: dict, root_link: str, protrusion: float, seed: int = 0) -> tuple[dict, dict]:
    """Scene-set fits `{link: LinkFit}` of every link but the root (on convex hulls) and each link's growth (m)."""
    fits, growth = {}, {}
    for k, (name, mesh) in enumerate(meshes.items()):
        if name == root_link:
            continue
        fits[name], growth[name] = fit_convex_link(mesh.convex_hull, protrusion, seed + k)
    return fits, growth


def coverage_report(meshes: dict, fits: dict, seed: int) -> dict:
    """Fraction of fresh surface samples inside the union, the worst miss, and the worst protrusion (mm)."""
    from lerobot_avoid_everything.robot.urdf_meshes import sample_surface

    per_link = {}
    for k, (name, mesh) in enumerate(meshes.items()):
        if name not in fits:
            continue
        fit = fits[name]
        points, _ = sample_surface(mesh, _EVAL_SAMPLES, seed + 7919 + k)
        excess = _excess(points, fit)
        per_link[name] = {
            "spheres": len(fit.radii),
            "inside_fraction": float((excess <= 0).mean()),
            "inside_fraction_1mm": float((excess <= 1e-3).mean()),
            "worst_miss_mm": float(max(excess.max(), 0.0) * 1e3),
            "worst_protrusion_mm": float(_protrusion(mesh, fit) * 1e3),
        }
    n = sum(v["spheres"] for v in per_link.values())
    weights = np.array([meshes[name].area for name in per_link])
    inside = np.array([v["inside_fraction"] for v in per_link.values()])
    inside1 = np.array([v["inside_fraction_1mm"] for v in per_link.values()])
    return {
        "spheres": n,
        "inside_fraction": float((inside * weights).sum() / weights.sum()),
        "inside_fraction_1mm": float((inside1 * weights).sum() / weights.sum()),
        "worst_miss_mm": max(v["worst_miss_mm"] for v in per_link.values()),
        "worst_protrusion_mm": max(v["worst_protrusion_mm"] for v in per_link.values()),
        "per_link": per_link,
    }


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = math.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)


def _protrusion(mesh, fit: LinkFit) -> float:
    """Largest distance from the union's boundary to the mesh, over boundary points outside the mesh."""
    import trimesh

    per_sphere = int(np.clip(36_000 // len(fit.radii), 60, 600))
    dirs = _fibonacci_sphere(per_sphere)
    pts = (fit.centers[:, None] + fit.radii[:, None, None] * dirs[None]).reshape(-1, 3)
    owner = np.repeat(np.arange(len(fit.radii)), per_sphere)
    on_boundary = np.ones(len(pts), dtype=bool)
    for s in range(0, len(pts), 2048):
        d = np.linalg.norm(pts[s : s + 2048, None] - fit.centers[None], axis=-1) - fit.radii
        d[np.arange(len(d)), owner[s : s + 2048]] = np.inf
        on_boundary[s : s + 2048] = (d > -1e-9).all(axis=1)
    boundary = pts[on_boundary]
    if len(boundary) == 0:
        return 0.0
    closest, dist, tri = trimesh.proximity.closest_point(mesh, boundary)
    outside = np.einsum("ij,ij->i", boundary - closest, mesh.face_normals[tri]) > 0
    return float(dist[outside].max()) if outside.any() else 0.0


def _rigid_groups_and_adjacency(urdf_path: Path) -> tuple[dict[str, int], set[tuple[int, int]]]:
    """Links joined by fixed joints share a group; groups joined by one movable joint are adjacent."""
    root = ET.parse(urdf_path).getroot()
    links = [link.get("name") for link in root.findall("link")]
    parent = {name: name for name in links}

    def find(x: str) -> str:
        while parent[x] != x:
            x = parent[x]
        return x

    joints = [(j.get("type"), j.find("parent").get("link"), j.find("child").get("link")) for j in root.findall("joint")]
    for kind, p, c in joints:
        if kind == "fixed":
            parent[find(c)] = find(p)
    roots = sorted({find(x) for x in links}, key=links.index)
    group = {x: roots.index(find(x)) for x in links}
    adjacent = {tuple(sorted((group[p], group[c]))) for kind, p, c in joints if kind != "fixed"}
    return group, adjacent


def self_collision_pairs(
    urdf_path: Path, sphere_links: list[str], centers: np.ndarray, radii: np.ndarray, reference_q: np.ndarray
) -> np.ndarray:
    """`(P, 2)` sphere index pairs to test for self-collision."""
    import pytorch_kinematics as pk
    import torch

    group, adjacent = _rigid_groups_and_adjacency(urdf_path)
    chain = pk.build_chain_from_urdf(urdf_path.read_bytes()).to(dtype=torch.float64)
    if len(reference_q) != len(chain.get_joint_parameter_names()):
        raise ValueError(
            f"`reference_q` has {len(reference_q)} values, the URDF has joints {chain.get_joint_parameter_names()}"
        )
    poses = chain.forward_kinematics(torch.as_tensor(reference_q, dtype=torch.float64)[None])
    world = np.stack(
        [
            poses[name].get_matrix()[0, :3, :3].numpy() @ c + poses[name].get_matrix()[0, :3, 3].numpy()
            for name, c in zip(sphere_links, centers, strict=True)
        ]
    )
    pairs = []
    for i in range(len(radii)):
        for j in range(i + 1, len(radii)):
            gi, gj = group[sphere_links[i]], group[sphere_links[j]]
            if gi == gj or tuple(sorted((gi, gj))) in adjacent:
                continue
            if np.linalg.norm(world[i] - world[j]) <= radii[i] + radii[j]:
                continue
            pairs.append((i, j))
    return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)


def _root_link(urdf_path: Path) -> str:
    root = ET.parse(urdf_path).getroot()
    children = {j.find("child").get("link") for j in root.findall("joint")}
    return next(link.get("name") for link in root.findall("link") if link.get("name") not in children)


def _sphere_rows(meshes: dict, fits: dict) -> tuple[list[str], np.ndarray, np.ndarray]:
    links = [name for name in meshes if name in fits for _ in fits[name].radii]
    centers = np.concatenate([fits[name].centers for name in meshes if name in fits])
    radii = np.concatenate([fits[name].radii for name in meshes if name in fits])
    return links, centers, radii


def _json_spheres(links: list[str], centers: np.ndarray, radii: np.ndarray) -> list[dict]:
    # Radii round up, so rounding never uncovers the surface.
    return [
        {"link": link, "center": [round(float(v), 6) for v in c], "radius": math.ceil(float(r) * 1e6) / 1e6}
        for link, c, r in zip(links, centers, radii, strict=True)
    ]


def spherize(
    urdf_path: Path, max_spheres: int, reference_q: np.ndarray, protrusion: float = 0.0035, seed: int = 0
) -> dict:
    """Both sets of a URDF: `spheres` (scene set, protrusion bound `protrusion` m), `self_spheres` (at most
    `max_spheres`) with their `self_collision_pairs`, and the measured `report` of each."""
    from lerobot_avoid_everything.robot.urdf_meshes import collision_meshes

    meshes = collision_meshes(urdf_path)
    hulls = {name: mesh.convex_hull for name, mesh in meshes.items()}
    scene_fits, growth = fit_scene_set(meshes, _root_link(urdf_path), protrusion, seed)
    scene_report = coverage_report(hulls, scene_fits, seed)
    scene_report["protrusion_bound_mm"] = (protrusion + max(growth.values())) * 1e3
    scene_report["tau_mm"] = protrusion * 1e3
    scene_report["growth_mm"] = {name: g * 1e3 for name, g in growth.items()}

    self_fits, tau = fit_robot(meshes, max_spheres, seed)
    self_links, self_centers, self_radii = _sphere_rows(meshes, self_fits)
    pairs = self_collision_pairs(urdf_path, self_links, self_centers, self_radii, reference_q)
    self_report = coverage_report(meshes, self_fits, seed)
    self_report["tau_mm"] = tau * 1e3
    return {
        "urdf": urdf_path.name,
        "method": "lerobot_avoid_everything.robot.spherize",
        "parameters": {
            "protrusion_mm": protrusion * 1e3,
            "max_self_spheres": max_spheres,
            "seed": seed,
            "reference_q": [float(v) for v in reference_q],
        },
        "spheres": _json_spheres(*_sphere_rows(meshes, scene_fits)),
        "self_spheres": _json_spheres(self_links, self_centers, self_radii),
        "self_collision_pairs": pairs.tolist(),
        "report": {"scene": scene_report, "self": self_report},
    }


def main(argv: list[str] | None = None) -> None:
    from lerobot_avoid_everything._cli import ArgumentParser
    from lerobot_avoid_everything.robot.constants import NEUTRAL_CONFIG
    from lerobot_avoid_everything.robot.description import ASSETS_DIR, URDF_PATH

    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--urdf", type=Path, default=URDF_PATH, help="URDF with collision meshes (default: the Panda)")
    parser.add_argument(
        "--protrusion-mm", type=float, default=3.5, help="scene set: how far a sphere may reach beyond the hull"
    )
    parser.add_argument("--max-self-spheres", type=int, default=60, help="self set: at most this many spheres")
    parser.add_argument(
        "--reference-q",
        type=float,
        nargs="*",
        default=None,
        help="a collision-free configuration, one value per movable joint (default: the Panda's neutral pose)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ASSETS_DIR / "collision_spheres.json")
    args = parser.parse_args(argv)
    if not 0 < args.protrusion_mm < 50:
        parser.error(f"--protrusion-mm must be in (0, 50), got {args.protrusion_mm}")
    if args.max_self_spheres < 1 or args.seed < 0:
        parser.error(f"--max-self-spheres must be >= 1 and --seed >= 0, got {args.max_self_spheres}, {args.seed}")
    if not args.urdf.is_file():
        parser.error(f"--urdf {args.urdf} is not a file")
    reference_q = np.asarray(args.reference_q if args.reference_q is not None else NEUTRAL_CONFIG, dtype=np.float64)
    result = spherize(args.urdf, args.max_self_spheres, reference_q, args.protrusion_mm * 1e-3, args.seed)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    for name, r in result["report"].items():
        print(
            f"{name} set: {r['spheres']} spheres (tau {r['tau_mm']:.1f} mm); surface inside:"
            f" {100 * r['inside_fraction']:.2f} % ({100 * r['inside_fraction_1mm']:.2f} % within 1 mm),"
            f" worst miss {r['worst_miss_mm']:.2f} mm, worst protrusion {r['worst_protrusion_mm']:.1f} mm"
        )
        for link, v in r["per_link"].items():
            print(f"  {link}: {v['spheres']} spheres, protrusion {v['worst_protrusion_mm']:.1f} mm")
    print(f"{len(result['self_collision_pairs'])} self-collision pairs; wrote {args.out}")


if __name__ == "__main__":
    main()
