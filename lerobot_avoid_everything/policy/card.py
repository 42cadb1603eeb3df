"""The model card pushed with a checkpoint, filled from real metadata: the network and training configs, the
dataset's generation parameters (`meta/avoid_everything.json` of builder datasets), the fine-tuning settings and,
when one was written next to the run (`<output_dir>/eval/results.json`), the evaluation table."""

from __future__ import annotations

import json
from dataclasses import asdict, is_dataclass
from pathlib import Path

NETWORK_FIELDS = (
    "num_robot_points",
    "num_obstacle_points",
    "num_target_points",
    "sa_widths",
    "sa_radii",
    "sa_max_neighbors",
    "dim_model",
    "n_heads",
    "n_layers",
    "dim_feedforward",
    "target_token",
    "goal_token",
    "delta_scale",
    "collision_loss_weight",
    "camera_cloud_share",
    "inference_precision",
)

TARGET_TOKEN = (
    "a **target-pose token** (a linear map of the target position and the first two columns of its rotation)"
    " joins the joint token; the target's gripper points stay in the cloud. Measured reason: with the target only"
    " in the cloud, the CPU preset learns the step's direction several times slower per sample"
    " (benchmarks/RESULTS.md of the project, 'Learning')."
)
GOAL_TOKEN = (
    "a **goal-configuration token** (a linear map of the normalised goal configuration `observation.goal` and"
    " of its difference from the joints). A target pose has many IK solutions; every rollout hands the policy the"
    " one chosen by the project's default rule (`task.choose_goal`: among the solutions clear of the observed"
    " obstacles, the one whose straight joint-space path from the start is least blocked, the nearest among"
    " equals; once per problem). The data's expert planned to the rule its dataset's `goal_rule` names: that one,"
    " or the nearest admissible solution (`nearest`)."
    " Measured reason: an expert free to end at any solution gives the same kind of target different arm"
    " shapes in different episodes, and a network given only the pose averages over them; with the goal, the"
    " MLP control and the Mπformer reach the non-neutral targets they missed (benchmarks/RESULTS.md of the"
    " project, 'learning_goal', per problem type)."
)


def deviations(config) -> str:
    """The card's paragraph on how the token set differs from the paper's appendix A."""
    found = [
        d for flag, d in (("target_token", TARGET_TOKEN), ("goal_token", GOAL_TOKEN)) if getattr(config, flag, False)
    ]
    if not found:
        return "Token set as in the paper's appendix A (point tokens, joint token, learned action token)."
    return (
        "Deviations from the paper's appendix A: "
        + "; and ".join(found)
        + " `target_token=false goal_token=false` gives the appendix's token set."
    )


def guard_text(config) -> str:
    """What the run-time guard does with this checkpoint, and how the evaluation reports it."""
    how = (
        f"`select_action` moves each command out of the obstacles the observation shows ({config.guard_scene_margin * 1000:g}"
        f" mm from the scene's primitives, {config.guard_cloud_margin * 1000:g} mm from a cloud's points), off"
        " self-collision, inside the joint limits and through nothing on the way (`lerobot_avoid_everything.collision"
        ".guard`), or holds the arm; a clear command passes unchanged. It reads only the observation the network reads:"
        " from a camera, what the camera does not show is unknown to it. `predict_action_chunk` is the network alone."
        " In the evaluation tables, `policy` is the network alone (the paper's protocol) and `policy_guarded` the same"
        " checkpoint through the guard, on the same problems."
    )
    if config.guard:
        return f"**On** (`guard=true`; `--policy.guard=false` turns it off): {how}"
    return f"**Off** (`guard=false`; `--policy.guard=true` turns it on). With it on, {how}"


def _json(value, indent: int | None = None) -> str:
    return json.dumps(asdict(value) if is_dataclass(value) else value, indent=indent, default=str)


def _table(rows: list[tuple[str, object]]) -> str:
    return "\n".join(["| setting | value |", "|---|---|", *(f"| {k} | `{v}` |" for k, v in rows)])


def evaluation_tables(eval_dir: Path) -> str:
    """The metrics table of every evaluation stored under `eval_dir` (`results.json`, or one per subfolder,
    e.g. `eval/cubby_depth/results.json`), each under a heading that says its problems and observation."""
    from lerobot_avoid_everything.results_table import markdown_table, type_table

    parts = []
    for path in sorted(eval_dir.glob("**/results.json")):
        results = json.loads(path.read_text())
        s = results.get("settings", {})
        where = (
            f"{s.get('num_problems')} fresh {s.get('family')} problems"
            if not s.get("dataset_root")
            else (f"the {s.get('split')} split of {s.get('dataset_root')}")
        )
        parts.append(
            f"### {where}, {s.get('obs_type', 'scene')} observation\n\nSuccess by problem type:\n\n"
            f"{type_table(results)}\n\nEvery metric:\n\n{markdown_table(results)}"
        )
    return "\n\n".join(parts)


def render_model_card(policy, cfg=None, dataset_meta=None, license: str | None = None, tags: list[str] | None = None):
    """A `huggingface_hub.ModelCard` for `policy` trained by `cfg` (a LeRobot `TrainPipelineConfig` or the
    fine-tuning config) on the dataset described by `dataset_meta`."""
    from huggingface_hub import ModelCard, ModelCardData

    import hub_cards

    pc = policy.config
    n_params = sum(p.numel() for p in policy.parameters())
    network = (
        _table([(f, getattr(pc, f)) for f in NETWORK_FIELDS if hasattr(pc, f)] + [("parameters", f"{n_params:,}")])
        + "\n\n"
        + deviations(pc)
    )
    dataset_id = cfg.dataset.repo_id if cfg is not None and cfg.dataset is not None else None
    training, finetune, evaluation, generation = "Not recorded (card rendered without a training config).", "", "", ""
    if cfg is not None:
        training = _table(
            [
                ("steps", cfg.steps),
                ("batch_size", cfg.batch_size),
                ("seed", cfg.seed),
                ("optimizer", _json(cfg.optimizer)),
                ("scheduler", _json(cfg.scheduler)),
            ]
        )
        if hasattr(cfg, "method"):  # the ROPE/DAgger fine-tuning config
            finetune = _table([("method", cfg.method), ("rope", _json(cfg.rope)), ("dagger", _json(cfg.dagger))])
        evaluation = evaluation_tables(Path(cfg.output_dir) / "eval") if cfg.output_dir else ""
    if not evaluation:
        evaluation = (
            "No evaluation was stored with this run. Write one before pushing with "
            "`python -m lerobot_avoid_everything.evaluation --policy-path <checkpoint> --output-dir <output_dir>/eval`."
        )
    if dataset_meta is not None and (Path(dataset_meta.root) / "meta" / "avoid_everything.json").exists():
        meta = json.loads((Path(dataset_meta.root) / "meta" / "avoid_everything.json").read_text())
        generation = _json({k: meta[k] for k in ("generation", "expert", "statistics") if k in meta}, indent=2)
    dataset_line = f"[{dataset_id}](https://huggingface.co/datasets/{dataset_id})" if dataset_id else "not recorded"
    if dataset_meta is not None:
        dataset_line += (
            f", {dataset_meta.total_episodes} episodes, {dataset_meta.total_frames} frames at {dataset_meta.fps} fps"
        )
    card_data = ModelCardData(
        license=license or "apache-2.0",
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=sorted({*(tags or []), "robotics", "lerobot", "avoid_everything", "motion-planning", "franka-panda"}),
        model_name="avoid_everything",
        datasets=dataset_id,
    )
    template = (Path(hub_cards.__file__).resolve().parent / "model_card.md").read_text()
    return ModelCard.from_template(
        card_data,
        template_str=template,
        repo_id=getattr(pc, "repo_id", None) or "<repo_id>",
        network=network,
        guard=guard_text(pc),
        training=training,
        dataset_line=dataset_line,
        generation=generation,
        finetune=finetune,
        evaluation=evaluation,
    )
