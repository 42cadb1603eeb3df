import json

EVAL = "lerobot_avoid_everything.evaluation"


def test_lerobot_eval_runs_a_tiny_checkpoint(tiny_checkpoint, lerobot_cli, tmp_path):
    out = tmp_path / "eval"
    r = lerobot_cli(
        "lerobot-eval",
        [
            f"--policy.path={tiny_checkpoint}",
            "--env.type=avoid_everything",
            "--env.task=cubby",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--policy.device=cpu",
            f"--output_dir={out}",
        ],
    )
    assert r.returncode == 0, r.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    overall = info["overall"]
    assert overall["n_episodes"] == 2
    assert any((out / "videos").rglob("*.mp4"))


def test_runner_evaluates_policy_and_baselines_from_a_dataset_split(
    tiny_checkpoint, cubby_dataset, run_module, tmp_path
):
    root, _ = cubby_dataset
    out = tmp_path / "runner"
    r = run_module(
        EVAL,
        [
            "--policy-path",
            str(tiny_checkpoint),
            "--dataset-root",
            str(root),
            "--split",
            "train",
            "--num-problems",
            "2",
            "--methods",
            "policy",
            "expert",
            "octomap_rrtconnect",
            "--obs-type",
            "depth",
            "--camera-size",
            "120",
            "160",
            "--rrtconnect-time-limit",
            "1",
            "--render-episodes",
            "1",
            "--output-dir",
            str(out),
        ],
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    for method in ("policy", "expert", "octomap_rrtconnect"):
        entry = results["methods"][method]
        assert entry["summary"]["n"] == 2 and len(entry["episodes"]) == 2
        for e in entry["episodes"]:
            assert e["family"] == "cubby" and e["problem_type"]
            if e["reached"]:  # the rollout stops at the step that reaches, within the task's 1 cm
                assert e["steps"] == e["reached_step"] and e["position_error_cm"] < 1.0
    # The dataset's episodes were solved by the expert: the oracle reaches them all without collision.
    expert = results["methods"]["expert"]["summary"]
    assert expert["reached_pct"] == 100.0 and expert["sphere_collision_pct"] == 0.0
    assert results["methods"]["policy"]["summary"]["ms_per_step"] > 0
    for name in ("results.md", "success_vs_step.png", "error_histograms.png", "rollout_policy_0.gif"):
        assert (out / name).stat().st_size > 100, name
    assert "octomap_rrtconnect" in (out / "results.md").read_text()
    assert results["methods"]["expert"]["summary"]["plan_found_pct"] == 100.0
    assert sum(results["methods"]["octomap_rrtconnect"]["failures"].values()) == 2  # every problem accounted for


def test_runner_rejects_inconsistent_settings(run_module, tmp_path):
    r = run_module(EVAL, ["--methods", "octomap_rrtconnect", "--obs-type", "scene"], cwd=tmp_path)
    assert r.returncode != 0 and "depth" in r.stderr
    r = run_module(EVAL, ["--methods", "policy"], cwd=tmp_path)
    assert r.returncode != 0 and "policy_path" in r.stderr
