import json

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.collision.batched import self_collision
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.description import URDF_PATH
from lerobot_avoid_everything.robot.spheres import sphere_centers, sphere_model
from lerobot_avoid_everything.robot.spherize import LinkFit, coverage_report
from lerobot_avoid_everything.robot.spherize import main as spherize_main
from lerobot_avoid_everything.robot.urdf_meshes import collision_meshes


def _fits(which: str):
    m = sphere_model().sphere_set(which)
    return {
        link: LinkFit(m.centers[m.link_ids == i], m.radii[m.link_ids == i])
        for i, link in enumerate(C.GEOMETRY_LINKS)
        if (m.link_ids == i).any()
    }


def test_sphere_sets_sizes_and_links():
    m = sphere_model()
    assert 50 <= m.self_set.num_spheres <= 64
    assert set(m.self_set.link_ids.tolist()) == set(range(len(C.GEOMETRY_LINKS)))
    assert (m.self_set.radii > 0.005).all() and (m.self_set.radii < 0.15).all()
    # The scene set: every moving link (the base is fixed to the world), small spheres.
    scene_links = {C.GEOMETRY_LINKS.index(n) for n in C.SCENE_COLLISION_LINKS}
    assert set(m.scene.link_ids.tolist()) == scene_links
    assert 500 <= m.scene.num_spheres <= 2000
    assert (m.scene.radii > 0.0).all() and (m.scene.radii < 0.1).all()


def test_scene_set_covers_the_hulls_and_barely_protrudes():
    """Fresh surface samples (not the fit's): the union holds all of each link's convex hull surface and reaches
    less than 5 mm beyond it, the bound the acceptance of near-wall grasps rests on."""
    hulls = {name: mesh.convex_hull for name, mesh in collision_meshes(URDF_PATH).items()}
    report = coverage_report(hulls, _fits("scene"), seed=987)
    assert report["inside_fraction"] == 1.0
    assert report["worst_miss_mm"] == 0.0
    assert report["worst_protrusion_mm"] < 5.0
    shipped = sphere_model().report["scene"]
    assert report["worst_protrusion_mm"] <= shipped["protrusion_bound_mm"] + 0.01  # mm; radii round up by 1 µm
    assert shipped["worst_protrusion_mm"] == pytest.approx(report["worst_protrusion_mm"], abs=0.5)


def test_self_set_covers_the_collision_meshes():
    report = coverage_report(collision_meshes(URDF_PATH), _fits("self"), seed=987)
    assert report["inside_fraction"] >= 0.995
    assert report["worst_miss_mm"] <= 5.0
    shipped = sphere_model().report["self"]
    assert abs(shipped["inside_fraction"] - report["inside_fraction"]) < 0.005
    assert shipped["worst_protrusion_mm"] == pytest.approx(report["worst_protrusion_mm"], abs=3.0)


def test_self_collision_pairs_skip_same_and_adjacent_links():
    m = sphere_model()
    own = m.self_set
    rigid_hand = {
        C.GEOMETRY_LINKS.index(n) for n in ("panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger")
    }
    for i, j in m.self_pairs:
        a, b = own.link_ids[i], own.link_ids[j]
        assert a != b
        if a in rigid_hand and b in rigid_hand:
            pytest.fail(f"pair {i, j} is on the rigid link7/hand/finger body")
        if abs(int(a) - int(b)) == 1 and max(a, b) <= C.GEOMETRY_LINKS.index("panda_link7"):
            pytest.fail(f"pair {i, j} is on adjacent links {a}, {b}")


def test_self_collision_verdicts():
    q = torch.as_tensor(C.NEUTRAL_CONFIG)[None]
    assert not bool(self_collision(q))
    # Fold the arm so the hand comes down onto the base: joint 2 back, elbow fully bent, wrist bent in.
    folded = torch.tensor([[0.0, -1.76, 0.0, -3.07, 0.0, 0.3, 0.0]], dtype=torch.float64)
    assert bool(self_collision(folded))


def test_refit_tool_for_another_robot(tmp_path):
    """The fitting tool is generic: a two-link arm of a box and a cylinder gets its own conservative set."""
    urdf = tmp_path / "toy.urdf"
    urdf.write_text(
        """<robot name="toy">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <link name="arm"><collision><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.04" length="0.3"/></geometry></collision></link>
  <link name="tip"><collision><geometry><box size="0.05 0.05 0.05"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.05"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="arm"/><child link="tip"/><origin xyz="0 0 0.35"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""
    )
    out = tmp_path / "spheres.json"
    spherize_main(["--urdf", str(urdf), "--max-self-spheres", "12", "--reference-q", "0", "0", "--out", str(out)])
    result = json.loads(out.read_text())
    assert 3 <= len(result["self_spheres"]) <= 12
    assert {s["link"] for s in result["self_spheres"]} == {"base", "arm", "tip"}
    assert result["report"]["self"]["inside_fraction"] >= 0.99
    # The scene set: the moving links only, covering them and reaching at most the bound beyond them.
    assert {s["link"] for s in result["spheres"]} == {"arm", "tip"}
    scene = result["report"]["scene"]
    assert scene["inside_fraction"] == 1.0
    assert scene["worst_protrusion_mm"] <= scene["protrusion_bound_mm"] + 0.01 < 5.0
    # base and tip are two joints apart, so they are tested against each other; base-arm is adjacent.
    links = [s["link"] for s in result["self_spheres"]]
    pair_links = {tuple(sorted((links[i], links[j]))) for i, j in result["self_collision_pairs"]}
    assert pair_links <= {("base", "tip")} and pair_links


def test_sphere_centers_bad_input():
    with pytest.raises(ValueError, match="`q`"):
        sphere_centers(torch.full((1, 7), float("nan")))
    np.testing.assert_array_equal(sphere_centers(torch.zeros(2, 7)).shape, (2, sphere_model().scene.num_spheres, 3))
    np.testing.assert_array_equal(
        sphere_centers(torch.zeros(2, 7), "self").shape, (2, sphere_model().self_set.num_spheres, 3)
    )
    with pytest.raises(ValueError, match="`which`"):
        sphere_centers(torch.zeros(1, 7), "coarse")
