import math

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.geometry import (
    Cuboid,
    Cylinder,
    pack_scene,
    primitive_areas,
    sample_scene_surface,
    scene_sdf,
)
from lerobot_avoid_everything.geometry.sdf import cuboid_sdf, cylinder_sdf


def _scene():
    cub, cyl = pack_scene(
        [
            Cuboid((0.5, 0.0, 0.2), (0.1, 0.4, 0.2), (0.9238795, 0.0, 0.0, 0.3826834)),
            Cuboid((0, 0.6, 0), (0.3, 0.3, 0.02)),
        ],
        [Cylinder((-0.4, 0.2, 0.3), 0.05, 0.3, (0.7071068, 0.7071068, 0.0, 0.0))],
        max_cuboids=4,
        max_cylinders=2,
    )
    return torch.as_tensor(cub)[None], torch.as_tensor(cyl)[None]


def test_points_lie_on_surfaces():
    cub, cyl = _scene()
    pts = sample_scene_surface(cub, cyl, 8192, torch.Generator().manual_seed(0))
    assert pts.shape == (1, 8192, 3) and pts.dtype == torch.float32
    assert float(scene_sdf(pts, cub, cyl).abs().max()) < 2e-6


def test_counts_are_proportional_to_area():
    cub, cyl = _scene()
    n = 60000
    pts = sample_scene_surface(cub, cyl, n, torch.Generator().manual_seed(1)).double()
    d = torch.cat([cuboid_sdf(pts, cub.double()), cylinder_sdf(pts, cyl.double())], dim=-1)[0]
    owner = d.abs().argmin(dim=-1)
    counts = torch.bincount(owner, minlength=d.shape[-1]).double()
    areas = primitive_areas(cub.double(), cyl.double())[0]
    expected = areas / areas.sum() * n
    real = areas > 0
    assert (counts[~real] == 0).all()
    # Binomial standard deviations: 5 sigma bounds.
    sigma = (expected * (1 - areas / areas.sum())).sqrt()
    assert ((counts[real] - expected[real]).abs() <= 5 * sigma[real] + 1).all(), (counts, expected)


def test_box_faces_are_sampled_by_area():
    cub, cyl = pack_scene([Cuboid((0, 0, 0.5), (0.1, 0.2, 0.4))], [])  # in the air: all six faces visible
    n = 80000
    p = sample_scene_surface(
        torch.as_tensor(cub)[None], torch.as_tensor(cyl)[None], n, torch.Generator().manual_seed(2)
    )[0] - torch.tensor([0.0, 0.0, 0.5])
    half = torch.tensor([0.05, 0.1, 0.2])
    on_face = (p.abs() - half).abs() < 1e-6  # (n, 3): which pair of faces each point is on
    frac = on_face.double().mean(0)
    areas = torch.tensor([0.2 * 0.4, 0.1 * 0.4, 0.1 * 0.2], dtype=torch.float64)
    torch.testing.assert_close(frac, areas / areas.sum(), atol=0.01, rtol=0)
    # Uniform on a face: the x coordinate on the big (y-z... here x-z) faces is uniform in [-0.05, 0.05].
    on_y = on_face[:, 1]
    hist = torch.histc(p[on_y, 2], bins=4, min=-0.2, max=0.2)
    assert float((hist / hist.sum() - 0.25).abs().max()) < 0.02


def test_faces_on_or_under_the_ground_get_no_points():
    """The floor's underside and the bottom of a box standing on the floor are never seen: no points there,
    and the floor's share of the cloud is its top face's."""
    from lerobot_avoid_everything.scenes.base import floor_slab

    floor = floor_slab()
    box = Cuboid((0.5, 0.0, 0.1), (0.2, 0.2, 0.2))  # stands on the floor (bottom face at z = 0)
    yawed = Cuboid((-0.5, 0.3, 0.15), (0.1, 0.3, 0.3), (np.cos(0.3), 0.0, 0.0, np.sin(0.3)))  # also on the floor
    cub, cyl = pack_scene([floor, box, yawed], [])
    p = sample_scene_surface(
        torch.as_tensor(cub)[None], torch.as_tensor(cyl)[None], 60000, torch.Generator().manual_seed(3)
    )[0]
    below = p[:, 2] < -1e-6
    assert bool((p[below, :2].abs().max(dim=-1).values > 1.0 - 1e-5).all())  # only the floor's thin sides
    # The boxes' bottom faces (at z = 0) are not sampled: the share at z <= 0 is the floor's top and sides.
    top = 2.0 * 2.0
    box_faces = 4 * 0.2 * 0.2 + 0.2 * 0.2
    yawed_faces = 2 * (0.1 * 0.3 + 0.3 * 0.3) + 0.1 * 0.3
    floor_sides = 4 * 2.0 * floor.size[2]
    expected = (top + floor_sides) / (top + floor_sides + box_faces + yawed_faces)
    assert abs(float((p[:, 2] < 1e-6).double().mean()) - expected) < 0.01


def test_cylinder_caps_and_side_by_area():
    cub, cyl = pack_scene([], [Cylinder((0, 0, 0), 0.1, 0.3)])
    n = 50000
    p = sample_scene_surface(
        torch.as_tensor(cub)[None], torch.as_tensor(cyl)[None], n, torch.Generator().manual_seed(3)
    )[0]
    on_cap = (p[:, 2].abs() - 0.15).abs() < 1e-6
    assert float(on_cap.double().mean()) == pytest.approx(0.1 / (0.1 + 0.3), abs=0.01)
    # Uniform over the cap's area: half the cap points lie within r/sqrt(2).
    rho = p[on_cap, :2].norm(dim=-1)
    assert float((rho < 0.1 / math.sqrt(2)).double().mean()) == pytest.approx(0.5, abs=0.02)


def test_seeded_and_batched():
    cub, cyl = _scene()
    cub2 = torch.cat([cub, cub.flip(1)])
    cyl2 = torch.cat([cyl, cyl])
    a = sample_scene_surface(cub2, cyl2, 4096, torch.Generator().manual_seed(7))
    b = sample_scene_surface(cub2, cyl2, 4096, torch.Generator().manual_seed(7))
    c = sample_scene_surface(cub2, cyl2, 4096, torch.Generator().manual_seed(8))
    torch.testing.assert_close(a, b)
    assert not torch.allclose(a, c)
    assert a.shape == (2, 4096, 3)


def test_batch_invariant_samples_of_a_scene_do_not_depend_on_the_other_rows():
    cub, cyl = _scene()
    other = cub.clone()
    other[:, :2, :3] += 0.3
    alone = sample_scene_surface(cub, cyl, 2048, torch.Generator().manual_seed(3), batch_invariant=True)
    for batch_cub, row in ((torch.cat([cub, other]), 0), (torch.cat([other, other, cub]), 2)):
        batch_cyl = cyl.expand(len(batch_cub), -1, -1)
        together = sample_scene_surface(
            batch_cub, batch_cyl, 2048, torch.Generator().manual_seed(3), batch_invariant=True
        )
        torch.testing.assert_close(together[row], alone[0])
    # Still the surface distribution: as many points per face area as the independent draws give.
    a = sample_scene_surface(cub, cyl, 8192, torch.Generator().manual_seed(0), batch_invariant=True)
    b = sample_scene_surface(cub, cyl, 8192, torch.Generator().manual_seed(0))
    torch.testing.assert_close(a.mean(1), b.mean(1), atol=0.01, rtol=0)
    torch.testing.assert_close(a.std(1), b.std(1), atol=0.01, rtol=0)


def test_empty_scene_and_bad_counts_raise():
    cub = torch.zeros(2, 3, 10)
    cub[0, 0] = torch.tensor([0, 0, 0, 1, 0, 0, 0, 0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match=r"scene\(s\) \[1\]"):
        sample_scene_surface(cub, torch.zeros(2, 0, 9), 16)
    with pytest.raises(ValueError, match="`num_points`"):
        sample_scene_surface(cub[:1], torch.zeros(1, 0, 9), 0)
    with pytest.raises(ValueError, match="`cylinders`"):
        sample_scene_surface(cub, torch.zeros(3, 0, 9), 16)
