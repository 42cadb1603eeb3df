"""Generate expert demonstrations into a LeRobotDataset v3: `python -m dataset_builders.generate --help`.

A thin command line over `lerobot_avoid_everything.data.generation` (sharded, resumable planning; the dataset
card; the Hub push), which says how the dataset is made.
"""

from __future__ import annotations

from lerobot_avoid_everything._cli import USER_ERRORS, ArgumentParser, error_text, flag_names, push_failed
from lerobot_avoid_everything._resources import check_hub_reachable, check_repo_id, resolve_path
from lerobot_avoid_everything.data.generation import GenerationConfig, build, push
from lerobot_avoid_everything.scenes.families import FAMILIES
from lerobot_avoid_everything.task import DEFAULT_GOAL_RULE, GOAL_RULES


def main(argv: list[str] | None = None) -> None:
    from lerobot_avoid_everything.expert import PLANNERS, ExpertConfig
    from lerobot_avoid_everything.expert.trajectory import TIMINGS

    d = ExpertConfig()
    p = ArgumentParser(prog="python -m dataset_builders.generate", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--family", default="cubby", help=f"one of {', '.join(FAMILIES)}, or several joined by ',' for a mixed dataset"
    )
    p.add_argument("--num-scenes", type=int, default=4)
    p.add_argument("--problems-per-scene", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="local processes (or Ray CPUs with --ray)")
    p.add_argument("--scenes-per-shard", type=int, default=2)
    p.add_argument("--root", required=True, help="output dataset folder (LeRobotDataset root)")
    p.add_argument(
        "--overwrite", action="store_true", help="replace whatever --root holds (by default only this builder's own)"
    )
    p.add_argument("--repo-id", default="local/avoid_everything", help="dataset repo id, e.g. user/ae_cubby")
    p.add_argument("--max-cuboids", type=int, default=GenerationConfig.max_cuboids)
    p.add_argument("--max-cylinders", type=int, default=GenerationConfig.max_cylinders)
    p.add_argument("--split", type=float, nargs=3, default=(0.8, 0.1, 0.1), metavar=("TRAIN", "VAL", "TEST"))
    p.add_argument(
        "--goal-rule",
        choices=tuple(GOAL_RULES),
        default=DEFAULT_GOAL_RULE,
        help="which IK solution of each target the expert plans to: the one rollouts are handed (default), or the"
        " nearest admissible one, whose demonstrations go around what is in the way (the data to fine-tune on)",
    )
    g = p.add_argument_group("expert")
    g.add_argument("--planner", choices=PLANNERS, default=d.planner)
    g.add_argument(
        "--check-budget", type=int, default=d.check_budget, help="validity checks per problem (the same plans anywhere)"
    )
    g.add_argument("--time-limit", type=float, default=d.time_limit, help="planning seconds per problem: a safety cap")
    g.add_argument("--margin", type=float, default=d.margin, help="obstacle margin, m (conservative expert: 0.02)")
    g.add_argument("--max-steps", type=int, default=d.max_steps)
    g.add_argument("--fps", type=int, default=d.fps)
    g.add_argument("--shortcut-iterations", type=int, default=d.shortcut_iterations)
    g.add_argument(
        "--timing",
        choices=sorted(TIMINGS),
        default=d.timing,
        help="which ends of each trajectory are at rest (see benchmarks/RESULTS.md, 'timing')",
    )
    p.add_argument("--ray", action="store_true", help="run shards as Ray tasks (local Ray unless --ray-address)")
    p.add_argument("--ray-address", default=None)
    p.add_argument("--push-to-hub", action="store_true", help="publish the dataset and its card to --repo-id")
    p.add_argument("--private", action="store_true")
    args = p.parse_args(argv)
    expert = {
        "planner": args.planner,
        "check_budget": args.check_budget,
        "time_limit": args.time_limit,
        "margin": args.margin,
        "max_steps": args.max_steps,
        "fps": args.fps,
        "shortcut_iterations": args.shortcut_iterations,
        "timing": args.timing,
    }
    # Every setting, and the root, checked before any planning: a mistake is one line naming its flag.
    try:
        if args.workers < 1:
            raise ValueError(f"`workers` must be >= 1, got {args.workers}")
        if args.ray_address and not args.ray:
            raise ValueError("`ray_address` is only used with --ray")
        ExpertConfig(**expert)
        cfg = GenerationConfig(
            family=args.family,
            num_scenes=args.num_scenes,
            problems_per_scene=args.problems_per_scene,
            seed=args.seed,
            scenes_per_shard=args.scenes_per_shard,
            max_cuboids=args.max_cuboids,
            max_cylinders=args.max_cylinders,
            split=tuple(args.split),
            expert=expert,
            goal_rule=args.goal_rule,
        )
        root = resolve_path(args.root, "root")
        check_repo_id(args.repo_id, "repo_id")
        if args.push_to_hub:  # before any planning: an offline push would fail after the whole build
            check_hub_reachable(args.repo_id, "push_to_hub")
    except USER_ERRORS as exc:
        p.error(flag_names(error_text(exc), p))
    try:  # what build checks itself (the root, the shards, the lock, the padding) comes before its planning too
        summary = build(cfg, root, args.repo_id, args.workers, args.ray, args.ray_address, overwrite=args.overwrite)
    except (*USER_ERRORS, RuntimeError) as exc:  # RuntimeError: the root in use, or no problem solved
        p.error(flag_names(error_text(exc), p))
    s = summary["statistics"]
    print(f"{s['solved']}/{s['problems']} problems solved ({100 * s['solve_rate']:.1f} %), splits {summary['splits']}")
    print(f"dataset written to {root}")
    if args.push_to_hub:
        try:
            push(root, args.repo_id, args.private)
        except Exception as exc:  # the network or the Hub failing now: the dataset is written and kept
            push_failed(p.prog, root, args.repo_id, exc)


if __name__ == "__main__":
    main()
