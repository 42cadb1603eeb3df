"""The CUDA path against the CPU (marker `cuda`, deselected by default; `pytest -m cuda`, which
`benchmarks/gpu_check.sh` runs on a GPU): the point operators' indices, forward kinematics, and the tiny policy's
action, loss and gradients agree."""

import pytest
import torch

pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (run by benchmarks/gpu_check.sh)"),
]
DEVICE = "cuda"


def test_farthest_points_and_ball_query_pick_the_same_indices():
    from lerobot_avoid_everything.policy.point_ops import ball_query, farthest_point_sample

    g = torch.Generator().manual_seed(0)
    points = torch.rand(3, 2048, 3, generator=g)
    cpu = farthest_point_sample(points, 256)
    gpu = farthest_point_sample(points.to(DEVICE), 256).cpu()
    torch.testing.assert_close(gpu, cpu)
    centres = points.gather(1, cpu[..., None].expand(-1, -1, 3).long())
    torch.testing.assert_close(
        ball_query(points.to(DEVICE), centres.to(DEVICE), 0.1, 16).cpu(), ball_query(points, centres, 0.1, 16)
    )


def test_forward_kinematics_agrees(random_configs):
    from lerobot_avoid_everything.robot.kinematics import forward_kinematics

    q = torch.as_tensor(random_configs(64))
    torch.testing.assert_close(forward_kinematics(q.to(DEVICE)).cpu(), forward_kinematics(q), atol=1e-10, rtol=0)


def test_the_tiny_policy_acts_and_learns_the_same(cubby_dataset, tiny_overrides, scene_policy):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, repo_id = cubby_dataset
    ds = LeRobotDataset(repo_id, root=root)
    frames = [ds[i] for i in range(4)]
    batch = {k: torch.stack([f[k] for f in frames]) for k in frames[0] if isinstance(frames[0][k], torch.Tensor)}
    results = []
    for device in ("cpu", DEVICE):
        torch.manual_seed(0)
        policy = scene_policy(**tiny_overrides, deterministic=True, input_noise_std=0.0, dropout=0.0).to(device)
        on = {k: v.to(device) for k, v in batch.items()}
        policy.eval()
        action = policy.select_action(on).cpu()
        policy.train()
        loss, _ = policy(on)
        loss.backward()
        results.append((action, loss.detach().cpu(), [p.grad.cpu() for p in policy.parameters()]))
    (a_cpu, l_cpu, g_cpu), (a_gpu, l_gpu, g_gpu) = results
    torch.testing.assert_close(a_gpu, a_cpu, atol=1e-4, rtol=0)
    torch.testing.assert_close(l_gpu, l_cpu, atol=1e-4, rtol=1e-4)
    for a, b in zip(g_gpu, g_cpu, strict=True):
        torch.testing.assert_close(a, b, atol=1e-3, rtol=1e-2)
