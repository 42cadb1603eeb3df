"""Push a finished checkpoint to the Hub with the project's model card, after evaluating it.

    python -m lerobot_avoid_everything.policy.push outputs/train/paper/checkpoints/last/pretrained_model \
        --repo-id you/ae_mpiformer

`lerobot-train --policy.push_to_hub=true` pushes when training ends, before the run can have been evaluated;
this pushes afterwards, so the card carries the evaluation table of `<output_dir>/eval/results.json` (written
by `python -m lerobot_avoid_everything.evaluation --output-dir <output_dir>/eval`).
"""

from __future__ import annotations

from pathlib import Path


def push(checkpoint: Path, repo_id: str, private: bool = False) -> str:
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    import lerobot_avoid_everything.policy  # noqa: F401  (registers the policy type for the config parser)
    from lerobot_avoid_everything.policy.loading import load_policy

    policy, pre, post = load_policy(str(checkpoint))
    cfg = TrainPipelineConfig.from_pretrained(checkpoint)
    cfg.output_dir = checkpoint.resolve().parents[2]  # <output_dir>/checkpoints/<step>/pretrained_model
    meta = LeRobotDatasetMetadata(cfg.dataset.repo_id, root=cfg.dataset.root)
    policy.config.repo_id, policy.config.private = repo_id, private
    policy.push_model_to_hub(cfg, dataset_meta=meta)
    pre.push_to_hub(repo_id)
    post.push_to_hub(repo_id)
    return f"https://huggingface.co/{repo_id}"


def main(argv: list[str] | None = None) -> None:
    from lerobot_avoid_everything._cli import USER_ERRORS, ArgumentParser, error_text, fail, flag_names
    from lerobot_avoid_everything._resources import check_hub_reachable, check_repo_id
    from lerobot_avoid_everything.policy.loading import resolve_checkpoint

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path, help="a checkpoint's pretrained_model folder")
    ap.add_argument("--repo-id", required=True, help="the Hub model repository, e.g. you/ae_mpiformer")
    ap.add_argument("--private", action="store_true")
    args = ap.parse_args(argv)
    try:
        resolve_checkpoint(args.checkpoint, "checkpoint")
        check_repo_id(args.repo_id, "repo_id")
        check_hub_reachable(args.repo_id, "push")
    except USER_ERRORS as exc:
        ap.error(flag_names(error_text(exc), ap))
    if not (args.checkpoint / "train_config.json").exists():
        ap.error(f"{args.checkpoint} has no train_config.json: pass a checkpoint's pretrained_model folder")
    try:
        print(push(args.checkpoint, args.repo_id, args.private))  # noqa: T201
    except Exception as exc:  # the network or the Hub failing mid-push: nothing local is lost
        fail(
            ap.prog,
            f"pushing {args.checkpoint} to {args.repo_id} failed ({type(exc).__name__}: {error_text(exc)[:200]})",
            1,
        )


if __name__ == "__main__":
    main()
