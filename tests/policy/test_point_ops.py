import numpy as np
import torch

from lerobot_avoid_everything.policy.point_ops import _fps_torch, ball_query, farthest_point_sample


def test_fps_matches_the_reference_loop():
    pts = torch.rand(3, 500, 3)
    fast = farthest_point_sample(pts, 64)  # fpsample on the CPU
    ref = _fps_torch(pts, 64, torch.zeros(3, dtype=torch.long))
    torch.testing.assert_close(fast, ref)
    # FPS property: the sampled set is well spread (min pairwise distance beats a random subset's).
    sel = pts[0, fast[0]]
    rand = pts[0, torch.randperm(500)[:64]]
    assert torch.pdist(sel).min() > torch.pdist(rand).min()


def test_ball_query_matches_brute_force():
    pts = torch.rand(2, 300, 3)
    centres = pts[:, :40]
    idx = ball_query(pts, centres, 0.15, 16, chunk=7)  # small chunks exercise the chunking
    assert idx.shape == (2, 40, 16)
    for b in range(2):
        for m in range(40):
            d = (pts[b] - centres[b, m]).norm(dim=-1)
            inside = torch.nonzero(d <= 0.15)[:, 0]
            expected = inside[:16].tolist()
            expected += [expected[0]] * (16 - len(expected))
            assert idx[b, m].tolist() == expected


def test_ball_query_of_an_isolated_centre_repeats_itself():
    pts = torch.tensor([[[0.0, 0, 0], [5.0, 5, 5], [5.1, 5, 5]]])
    idx = ball_query(pts, pts[:, :1], 0.5, 4)
    assert idx.tolist() == [[[0, 0, 0, 0]]]
    assert np.all(np.asarray(idx) >= 0)
