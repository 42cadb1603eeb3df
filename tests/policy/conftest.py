import pytest

from dataset_builders.generate import GenerationConfig, build


@pytest.fixture(scope="session")
def tiny_overrides() -> dict:
    """The smallest network that exercises every piece (3 SA layers, a transformer layer)."""
    return {
        "num_robot_points": 64, "num_obstacle_points": 128, "num_target_points": 16, "sa_max_neighbors": 8,
        "sa_widths": [[8, 8], [16, 16], [32, 32]], "dim_model": 32, "n_heads": 2, "n_layers": 1,
        "dim_feedforward": 64,
    }  # fmt: skip


@pytest.fixture(scope="session")
def cubby_dataset(tmp_path_factory):
    """A small cubby dataset made by the builder: (root, repo_id)."""
    root = tmp_path_factory.mktemp("policy_data") / "cubby"
    cfg = GenerationConfig(family="cubby", num_scenes=2, problems_per_scene=3, seed=1, expert={"time_limit": 0.1})
    build(cfg, root, "local/policy_cubby", progress=False)
    return root, "local/policy_cubby"
