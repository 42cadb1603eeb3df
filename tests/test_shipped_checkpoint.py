"""The checkpoint shipped in the package: found by its command, loaded offline as LeRobot loads any policy,
and it reaches fresh problems it has never seen (closed loop through the evaluation runner)."""

import subprocess
import sys

from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT, cpu_checkpoint

# The shipped checkpoint solves about 70 % of fresh tabletop problems and reaches every one of them
# (benchmarks/RESULTS.md, "shipped"); an untrained or broken one solves none, and the checkpoint it replaced
# (trained without goal configurations) reached the neutral pose only: 0 % of the other two problem types. The
# problem sets below are fixed (seeded), so the figures are exact (70 % overall, 67-75 % per type here).
MIN_SUCCESS_PCT = 40.0
MIN_SUCCESS_PCT_PER_TYPE = 30.0


def test_the_command_prints_a_loadable_checkpoint():
    r = subprocess.run(
        [sys.executable, "-m", "lerobot_avoid_everything.checkpoints"], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(CPU_CHECKPOINT)
    assert {"config.json", "model.safetensors", "README.md"} <= {p.name for p in cpu_checkpoint().iterdir()}
    assert (cpu_checkpoint() / "model.safetensors").stat().st_size < 8 * 2**20  # a few MB, fit for a wheel


def test_shipped_checkpoint_solves_fresh_tabletop_problems(tmp_path):
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate

    results = evaluate(
        EvalSettings(
            methods=("policy",),
            policy_path=str(cpu_checkpoint()),
            family="tabletop",
            num_problems=20,
            seed=31_337,
            batch_size=20,
            render_episodes=0,
            output_dir=str(tmp_path),
        ),
        progress=lambda m: None,
    )
    summary = results["methods"]["policy"]["summary"]
    assert summary["success_pct"] >= MIN_SUCCESS_PCT, summary
    by_type = {g: v["success_pct"] for g, v in results["methods"]["policy"]["by_group"].items()}
    assert set(by_type) == {"tabletop/neutral-goal", "tabletop/neutral-start", "tabletop/task-oriented"}
    assert min(by_type.values()) >= MIN_SUCCESS_PCT_PER_TYPE, by_type  # every target, not only home


def test_lerobot_eval_runs_the_shipped_checkpoint_and_it_reaches(lerobot_cli, tmp_path):
    import json

    out = tmp_path / "eval"
    r = lerobot_cli(
        "lerobot-eval",
        [
            f"--policy.path={cpu_checkpoint()}",
            "--env.type=avoid_everything",
            "--env.task=tabletop",
            "--eval.n_episodes=10",
            "--eval.batch_size=10",
            "--policy.device=cpu",
            f"--output_dir={out}",
        ],
    )
    assert r.returncode == 0, r.stderr[-3000:]
    overall = json.loads((out / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 10 and overall["pc_success"] >= MIN_SUCCESS_PCT, overall
