"""The model card LeRobot's push writes for this policy is the project's, filled from the run's real metadata."""

import json
from pathlib import Path
from types import SimpleNamespace

import pytest


@pytest.fixture(scope="module")
def run_parts(tiny_checkpoint, cubby_dataset, tmp_path_factory):
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    import lerobot_avoid_everything.policy  # noqa: F401  (registers the policy type for the config parser)
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate, load_policy

    out = tmp_path_factory.mktemp("run")
    cfg = TrainPipelineConfig.from_pretrained(tiny_checkpoint)
    cfg.output_dir = out
    evaluate(
        EvalSettings(
            methods=("policy", "policy_guarded"),
            policy_path=str(tiny_checkpoint),
            num_problems=2,
            seed=5,
            render_episodes=0,
            output_dir=str(out / "eval"),
        ),
        progress=lambda m: None,
    )
    policy, _, _ = load_policy(str(tiny_checkpoint))
    root, repo_id = cubby_dataset
    return policy, cfg, LeRobotDatasetMetadata(repo_id, root=root)


def test_card_carries_training_generation_and_evaluation(run_parts):
    policy, cfg, meta = run_parts
    card = policy.generate_model_card(
        cfg.dataset.repo_id, "avoid_everything", None, ["mytag"], cfg=cfg, dataset_meta=meta
    )
    text = str(card)
    generation = json.loads((meta.root / "meta" / "avoid_everything.json").read_text())["generation"]
    assert f'"num_scenes": {generation["num_scenes"]}' in text
    assert f"| steps | `{cfg.steps}` |" in text and f"| batch_size | `{cfg.batch_size}` |" in text
    assert f"{sum(p.numel() for p in policy.parameters()):,}" in text
    assert "| method |" in text and "| **policy** |" in text  # the evaluation table
    assert card.data.datasets == [cfg.dataset.repo_id] or card.data.datasets == cfg.dataset.repo_id
    assert "mytag" in card.data.tags and "No evaluation" not in text
    # The guard: its setting, and both figures on the same problems.
    assert "## Run-time guard" in text and "**On** (`guard=true`" in text and "| **policy_guarded** |" in text
    policy.config.guard = False
    try:
        off = str(policy.generate_model_card(cfg.dataset.repo_id, "avoid_everything", None, [], cfg=cfg))
    finally:
        policy.config.guard = True
    assert "**Off** (`guard=false`" in off


def test_push_writes_the_card(run_parts, monkeypatch, tmp_path):
    from huggingface_hub import HfApi

    policy, cfg, meta = run_parts
    policy.config.repo_id = "someone/ae_tiny"
    pushed = {}

    class _Repo:
        repo_id = "someone/ae_tiny"

    def upload_folder(self, repo_id, folder_path, **kw):  # the Hub cannot be reached here: keep what would go up
        pushed.update({p.name: p.read_bytes() for p in Path(folder_path).iterdir()})
        return SimpleNamespace(repo_url=SimpleNamespace(url=f"https://huggingface.co/{repo_id}"))

    monkeypatch.setattr(HfApi, "create_repo", lambda self, **kw: _Repo())
    monkeypatch.setattr(HfApi, "upload_folder", upload_folder)
    policy.push_model_to_hub(cfg, dataset_meta=meta)
    readme = pushed["README.md"].decode()
    assert "| **policy** |" in readme  # the evaluation written next to the run
    assert "the Mπformer of Avoid Everything" in readme and "--policy.path=someone/ae_tiny" in readme
    assert {"model.safetensors", "config.json", "train_config.json"} <= set(pushed)
