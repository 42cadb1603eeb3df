"""`python -m lerobot_avoid_everything.evaluation`: evaluate a checkpoint and/or the classical baselines.

Examples:
  python -m lerobot_avoid_everything.evaluation --policy-path outputs/train/.../pretrained_model \\
      --dataset-root data/cubby --split test --obs-type depth --methods policy expert octomap_rrtconnect
  python -m lerobot_avoid_everything.evaluation --methods expert --family tabletop --num-problems 20
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

from lerobot_avoid_everything._cli import USER_ERRORS, ArgumentParser, error_text, fail, flag_names
from lerobot_avoid_everything._resources import ResourceError
from lerobot_avoid_everything.evaluation.runner import METHODS, EvalSettings, evaluate
from lerobot_avoid_everything.task import NoAdmissibleGoalError


def parse_args(argv: list[str] | None = None) -> EvalSettings:
    ap = ArgumentParser(
        prog="python -m lerobot_avoid_everything.evaluation",
        description="Evaluate a policy checkpoint and the classical baselines on the MuJoCo Panda reaching task.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n", 2)[2],
    )
    d = argparse.Namespace(**{f.name: f.default for f in dataclasses.fields(EvalSettings)})
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(d.methods))
    ap.add_argument(
        "--policy-path", help="a checkpoint's pretrained_model folder (for methods `policy` and `policy_guarded`)"
    )
    ap.add_argument("--dataset-root", help="take problems from this generated dataset's --split")
    ap.add_argument("--split", default=d.split)
    ap.add_argument(
        "--family", default=None, help=f"sample fresh problems of this family (default {d.family}; no --dataset-root)"
    )
    ap.add_argument("--num-problems", type=int, default=d.num_problems)
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--obs-type", choices=("scene", "depth"), default=d.obs_type)
    ap.add_argument("--batch-size", type=int, default=d.batch_size)
    ap.add_argument("--episode-length", type=int, default=d.episode_length)
    ap.add_argument("--camera-size", type=int, nargs=2, metavar=("H", "W"), default=list(d.camera_size))
    ap.add_argument("--rrtconnect-time-limit", type=float, default=d.rrtconnect_time_limit)
    ap.add_argument("--render-episodes", type=int, default=d.render_episodes)
    ap.add_argument("--device", default=d.device)
    ap.add_argument("--output-dir", default=d.output_dir)
    a = ap.parse_args(argv)
    if a.family is not None and a.dataset_root is not None:
        ap.error("--family is not used with --dataset-root: a dataset's problems carry their own family; drop one")
    try:
        return EvalSettings(
            methods=tuple(a.methods),
            policy_path=a.policy_path,
            dataset_root=a.dataset_root,
            split=a.split,
            family=a.family or d.family,
            num_problems=a.num_problems,
            seed=a.seed,
            obs_type=a.obs_type,
            batch_size=a.batch_size,
            episode_length=a.episode_length,
            camera_size=tuple(a.camera_size),
            rrtconnect_time_limit=a.rrtconnect_time_limit,
            render_episodes=a.render_episodes,
            device=a.device,
            output_dir=a.output_dir,
        )
    except USER_ERRORS as exc:  # the settings, the checkpoint and the dataset, checked before any method runs
        ap.error(flag_names(error_text(exc), ap))


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    settings = parse_args(argv)
    try:
        results = evaluate(settings, progress=lambda msg: print(msg, flush=True))
    except (ResourceError, NoAdmissibleGoalError) as exc:  # another evaluation there, a corrupt data file; no problem
        fail(
            "python -m lerobot_avoid_everything.evaluation", flag_names(error_text(exc), {"output_dir": "--output-dir"})
        )
    from lerobot_avoid_everything.results_table import markdown_table, summary_lines, type_table

    print(type_table(results))
    print()
    print(markdown_table(results))
    print("\n".join(summary_lines(results)))
    print(f"results, plots and rollouts: {os.path.abspath(settings.output_dir)}")


if __name__ == "__main__":
    main(sys.argv[1:])
