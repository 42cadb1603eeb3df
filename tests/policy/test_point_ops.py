import pytest
import torch

from lerobot_avoid_everything.policy.point_ops import _ball_query_torch, _fps_torch, ball_query, farthest_point_sample

# The CPU kernel (numba) and the device path (plain torch, chunked) must agree index for index.
BALL_QUERIES = {
    "cpu-kernel": ball_query,
    "torch": lambda pts, ctr, r, k, chunk=512: _ball_query_torch(pts, ctr, r, k, chunk),
}


def test_fps_matches_the_reference_loop():
    pts = torch.rand(3, 500, 3)
    torch.manual_seed(3)
    fast = farthest_point_sample(pts, 64, random_start=True)  # fpsample's exact loop on the CPU
    torch.manual_seed(3)
    start = torch.randint(0, 500, (3,))
    torch.testing.assert_close(fast, _fps_torch(pts, 64, start))
    # FPS property: the sampled set is well spread (min pairwise distance beats a random subset's).
    sel = pts[0, fast[0]]
    rand = pts[0, torch.randperm(500)[:64]]
    assert torch.pdist(sel).min() > torch.pdist(rand).min()


def test_cpu_fps_kernel_gives_fpsamples_exact_indices_ties_included():
    """The batched kernel replaced one `fpsample.fps_sampling` call per cloud: the same indices, also where
    distances tie (duplicated points, coordinates on a grid), so checkpoints keep their actions."""
    import fpsample

    gen = torch.Generator().manual_seed(0)
    for trial in range(12):
        pts = torch.rand(4, 300, 3, generator=gen)
        if trial % 3 == 1:
            pts[:, 150:] = pts[:, :150]  # every point twice
        if trial % 3 == 2:
            pts = (pts * 4).round() / 4  # a coarse grid: many equal distances
        torch.manual_seed(trial)
        ours = farthest_point_sample(pts, 100, random_start=True)
        torch.manual_seed(trial)
        start = torch.randint(0, 300, (4,))
        for b in range(4):
            theirs = fpsample.fps_sampling(pts[b].numpy(), 100, start_idx=int(start[b]))
            assert ours[b].tolist() == theirs.astype(int).tolist(), (trial, b)


def _coverage_radius(pts: torch.Tensor, idx: torch.Tensor) -> float:
    return torch.cdist(pts, pts[idx]).min(dim=1).values.max().item()


def test_quick_fps_on_large_clouds_covers_like_the_exact_loop():
    pts = torch.rand(2, 3000, 3)
    quick = farthest_point_sample(pts, 750)  # deterministic, large: QuickFPS
    torch.testing.assert_close(farthest_point_sample(pts, 750), quick, rtol=0, atol=0)
    exact = _fps_torch(pts, 750, torch.zeros(2, dtype=torch.long))
    for b in range(2):
        assert len(set(quick[b].tolist())) == 750
        assert _coverage_radius(pts[b], quick[b]) <= 1.05 * _coverage_radius(pts[b], exact[b])


@pytest.mark.parametrize("impl", BALL_QUERIES)
def test_ball_query_matches_brute_force(impl):
    pts = torch.rand(2, 300, 3)
    centres = pts[:, :40]
    idx = BALL_QUERIES[impl](pts, centres, 0.15, 16, chunk=7)  # small chunks exercise the chunking
    assert idx.shape == (2, 40, 16)
    for b in range(2):
        for m in range(40):
            d = (pts[b] - centres[b, m]).norm(dim=-1)
            inside = torch.nonzero(d <= 0.15)[:, 0]
            expected = inside[:16].tolist()
            expected += [expected[0]] * (16 - len(expected))
            assert idx[b, m].tolist() == expected


@pytest.mark.parametrize("impl", BALL_QUERIES)
def test_ball_query_of_an_isolated_or_empty_ball(impl):
    pts = torch.tensor([[[0.0, 0, 0], [5.0, 5, 5], [5.1, 5, 5]]])
    assert BALL_QUERIES[impl](pts, pts[:, 1:2], 0.5, 4).tolist() == [[[1, 2, 1, 1]]]
    # a centre with no point in its ball still gets valid indices
    idx = BALL_QUERIES[impl](pts, torch.tensor([[[9.0, 9, 9]]]), 0.5, 4)
    assert idx.tolist() == [[[0, 0, 0, 0]]]
