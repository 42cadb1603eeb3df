import numpy as np
import pytest
import torch
import trimesh

from lerobot_avoid_everything.geometry import (
    Cuboid,
    Cylinder,
    matrix_to_pose,
    matrix_to_quaternion,
    pack_scene,
    pose_to_matrix,
    quaternion_to_matrix,
    scene_sdf,
    unpack_scene,
)


def _random_quat(rng):
    q = rng.normal(size=4)
    return tuple(q / np.linalg.norm(q))


def _brute_force_sdf(points: np.ndarray, meshes: list) -> np.ndarray:
    """Reference: distance to the nearest triangle of a fine mesh, negative inside (ray-cast containment)."""
    best = np.full(len(points), np.inf)
    for mesh in meshes:
        _, dist, _ = trimesh.proximity.closest_point(mesh, points)
        signed = np.where(mesh.contains(points), -dist, dist)
        best = np.minimum(best, signed)
    return best


def _mesh_of(prim) -> trimesh.Trimesh:
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(torch.tensor(prim.quaternion_wxyz, dtype=torch.float64)).numpy()
    T[:3, 3] = prim.center
    if isinstance(prim, Cuboid):
        mesh = trimesh.creation.box(extents=prim.size)
    else:
        mesh = trimesh.creation.cylinder(radius=prim.radius, height=prim.height, sections=1024)
    mesh.apply_transform(T)
    return mesh


def test_sdf_matches_brute_force(rng):
    cubs = [Cuboid(rng.uniform(-0.3, 0.3, 3), rng.uniform(0.05, 0.3, 3), _random_quat(rng)) for _ in range(3)]
    cyls = [
        Cylinder(
            rng.uniform(-0.3, 0.3, 3), float(rng.uniform(0.03, 0.15)), float(rng.uniform(0.05, 0.3)), _random_quat(rng)
        )
        for _ in range(2)
    ]
    cub, cyl = pack_scene(cubs, cyls, max_cuboids=5, max_cylinders=4)  # with padding rows
    points = rng.uniform(-0.6, 0.6, (3000, 3))
    ref = _brute_force_sdf(points, [_mesh_of(p) for p in cubs + cyls])
    got = scene_sdf(
        torch.as_tensor(points)[None],
        torch.as_tensor(cub, dtype=torch.float64)[None],
        torch.as_tensor(cyl, dtype=torch.float64)[None],
    )[0].numpy()
    assert (ref < 0).mean() > 0.02  # the sample has points inside
    np.testing.assert_allclose(got, ref, atol=5e-5)  # the reference cylinder is a 1024-gon


def test_sdf_batches_scenes_independently(rng):
    a = pack_scene([Cuboid((0, 0, 0), (0.2, 0.2, 0.2))], [], 2, 1)
    b = pack_scene([], [Cylinder((1, 0, 0), 0.1, 0.2)], 2, 1)
    cub = torch.as_tensor(np.stack([a[0], b[0]]), dtype=torch.float64)
    cyl = torch.as_tensor(np.stack([a[1], b[1]]), dtype=torch.float64)
    p = torch.tensor([[[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]]], dtype=torch.float64)
    d = scene_sdf(p, cub, cyl)
    torch.testing.assert_close(d, torch.tensor([[-0.1], [0.9]], dtype=torch.float64))


def test_padding_anywhere_changes_no_distance_or_gradient(rng):
    """Scenes padded differently in one batch (real rows first, last, between zero rows, none at all) give the
    distances and gradients of each scene alone without padding (to rounding: the matmul's width differs)."""
    cub_rows = [
        [Cuboid(rng.uniform(-0.3, 0.3, 3), rng.uniform(0.05, 0.3, 3), _random_quat(rng)) for _ in range(n)]
        for n in (2, 3, 1, 0)
    ]
    cyl_rows = [[Cylinder(rng.uniform(-0.3, 0.3, 3), 0.05, 0.2, _random_quat(rng))] for _ in range(3)] + [[]]
    packed = [pack_scene(c, y, max_cuboids=6, max_cylinders=3) for c, y in zip(cub_rows, cyl_rows, strict=True)]
    cub = torch.as_tensor(np.stack([c for c, _ in packed]), dtype=torch.float64)
    cyl = torch.as_tensor(np.stack([y for _, y in packed]), dtype=torch.float64)
    cub[1] = cub[1].roll(3, dims=0)  # real rows last
    cub[2] = cub[2].roll(2, dims=0)  # a real row between zero rows
    cyl[0] = cyl[0].roll(1, dims=0)
    points = torch.tensor(rng.uniform(-0.5, 0.5, (4, 50, 3)), requires_grad=True)
    batched = scene_sdf(points, cub, cyl)
    (grad,) = torch.autograd.grad(torch.relu(0.1 - batched).sum(), points)
    for b in range(3):
        alone_points = points[b : b + 1].detach().requires_grad_(True)
        keep_cub, keep_cyl = (cub[b] != 0).any(-1), (cyl[b] != 0).any(-1)
        alone = scene_sdf(alone_points, cub[b : b + 1, keep_cub], cyl[b : b + 1, keep_cyl])
        (alone_grad,) = torch.autograd.grad(torch.relu(0.1 - alone).sum(), alone_points)
        torch.testing.assert_close(batched[b : b + 1], alone, rtol=0, atol=1e-12)
        torch.testing.assert_close(grad[b : b + 1], alone_grad, rtol=0, atol=1e-12)
    assert torch.isinf(batched[3]).all() and (grad[3] == 0).all()  # the empty scene


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_compiled_cpu_sdf_equals_the_torch_definition(rng, dtype):
    """The CPU's compiled pass gives the torch expression's distances and gradients, ties included: a duplicated
    box, a cylinder equal to nothing, points inside, on a face, at a centre (the gradient's even splits)."""
    from lerobot_avoid_everything.geometry.sdf import scene_sdf_reference

    scenes = []
    for _ in range(3):
        cubs = [Cuboid(rng.uniform(-0.3, 0.3, 3), rng.uniform(0.05, 0.3, 3), _random_quat(rng)) for _ in range(3)]
        cyls = [Cylinder(rng.uniform(-0.3, 0.3, 3), 0.08, 0.25, _random_quat(rng)) for _ in range(2)]
        scenes.append(pack_scene([*cubs, cubs[0]], cyls, max_cuboids=6, max_cylinders=3))
    scenes.append(pack_scene([Cuboid((0, 0, 0), (0.2, 0.2, 0.2))], [Cylinder((0.5, 0, 0), 0.1, 0.2)], 6, 3))
    cub = torch.as_tensor(np.stack([c for c, _ in scenes]), dtype=dtype)
    cyl = torch.as_tensor(np.stack([y for _, y in scenes]), dtype=dtype)
    points = torch.as_tensor(rng.uniform(-0.5, 0.5, (4, 400, 3)), dtype=dtype)
    points[3, :4] = torch.tensor([[0, 0, 0], [0.5, 0, 0], [0.1, 0.05, 0.0], [0.25, 0, 0]], dtype=dtype)
    points.requires_grad_(True)
    got = scene_sdf(points, cub, cyl)
    want = scene_sdf_reference(points, cub, cyl)
    assert (want < 0).float().mean() > 0.02
    tol = {"rtol": 0, "atol": 1e-12 if dtype == torch.float64 else 1e-5}
    torch.testing.assert_close(got, want, **tol)
    upstream = torch.as_tensor(rng.normal(size=(4, 400)), dtype=dtype)
    (g_got,) = torch.autograd.grad((got * upstream).sum(), points)
    (g_want,) = torch.autograd.grad((want * upstream).sum(), points)
    torch.testing.assert_close(g_got, g_want, **tol)


def test_empty_scene_is_infinitely_far():
    d = scene_sdf(torch.zeros(1, 4, 3), torch.zeros(1, 3, 10), torch.zeros(1, 0, 9))
    assert torch.isinf(d).all() and (d > 0).all()


def test_sdf_gradients_are_finite_everywhere():
    cub, cyl = pack_scene([Cuboid((0, 0, 0), (0.2, 0.2, 0.2))], [Cylinder((1, 0, 0), 0.1, 0.2)])
    # Centre of each primitive, a box edge, a box corner, and the cylinder's axis outside it.
    p = torch.tensor([[[0, 0, 0], [1, 0, 0], [0.1, 0.1, 0.0], [0.1, 0.1, 0.1], [1.0, 0.0, 0.3]]], dtype=torch.float64)
    p.requires_grad_(True)
    scene_sdf(
        p, torch.as_tensor(cub, dtype=torch.float64)[None], torch.as_tensor(cyl, dtype=torch.float64)[None]
    ).sum().backward()
    assert torch.isfinite(p.grad).all()
    # Outside a face, the gradient is the face normal.
    q = torch.tensor([[[0.3, 0.0, 0.0]]], dtype=torch.float64, requires_grad=True)
    scene_sdf(
        q, torch.as_tensor(cub, dtype=torch.float64)[None], torch.as_tensor(cyl, dtype=torch.float64)[None]
    ).sum().backward()
    torch.testing.assert_close(q.grad, torch.tensor([[[1.0, 0.0, 0.0]]], dtype=torch.float64))


def test_quaternion_round_trip(rng):
    q = torch.as_tensor(np.array([_random_quat(rng) for _ in range(100)]))
    q = torch.where(q[:, :1] < 0, -q, q)
    torch.testing.assert_close(matrix_to_quaternion(quaternion_to_matrix(q)), q)
    pose = torch.cat([torch.randn(100, 3, dtype=torch.float64), q], dim=1)
    torch.testing.assert_close(matrix_to_pose(pose_to_matrix(pose)), pose)


def test_pack_unpack_round_trip():
    cubs = [Cuboid((0.1, 0.2, 0.3), (0.1, 0.2, 0.3))]
    cyls = [Cylinder((0.0, 0.5, 0.1), 0.05, 0.2)]
    cub, cyl = pack_scene(cubs, cyls, 4, 3)
    assert cub.shape == (4, 10) and cyl.shape == (3, 9) and cub.dtype == np.float32
    back_cubs, back_cyls = unpack_scene(cub, cyl)
    assert len(back_cubs) == 1 and len(back_cyls) == 1
    np.testing.assert_allclose(back_cubs[0].size, (0.1, 0.2, 0.3), rtol=1e-6)
    assert back_cyls[0].radius == pytest.approx(0.05)


@pytest.mark.parametrize(
    "cub, cyl, match",
    [
        (
            torch.tensor([[[0, 0, 0, 1, 0, 0, 0, 0.1, 0.0, 0.1]]]),
            torch.zeros(1, 0, 9),
            r"`cuboids` row \(0, 0\).*sizes",
        ),
        (torch.tensor([[[0, 0, 0, 0.5, 0, 0, 0, 0.1, 0.1, 0.1]]]), torch.zeros(1, 0, 9), r"`cuboids` row.*quaternion"),
        (torch.zeros(1, 1, 10), torch.tensor([[[0, 0, 0, 1, 0, 0, 0, -0.1, 0.2]]]), r"`cylinders` row"),
        (torch.zeros(1, 1, 9), torch.zeros(1, 0, 9), r"`cuboids`.*shape"),
        (torch.zeros(1, 1, 10), torch.zeros(2, 1, 9), r"`cylinders`.*shape"),
        (torch.full((1, 1, 10), float("nan")), torch.zeros(1, 0, 9), r"`cuboids`.*non-finite"),
    ],
)
def test_bad_scenes_are_named(cub, cyl, match):
    with pytest.raises(ValueError, match=match):
        scene_sdf(torch.zeros(1, 2, 3), cub, cyl)


def test_bad_points_are_named():
    with pytest.raises(ValueError, match="`points`"):
        scene_sdf(torch.zeros(1, 2, 2), torch.zeros(1, 1, 10), torch.zeros(1, 0, 9))
    with pytest.raises(ValueError, match="`points`"):
        scene_sdf(torch.tensor([[[float("nan"), 0, 0]]]), torch.zeros(1, 1, 10), torch.zeros(1, 0, 9))
    with pytest.raises(ValueError, match="`points`.*dtype"):
        scene_sdf(torch.zeros(1, 2, 3, dtype=torch.float64), torch.zeros(1, 1, 10), torch.zeros(1, 0, 9))
