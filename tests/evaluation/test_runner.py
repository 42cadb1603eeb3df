import json
import shutil

import numpy as np
import pytest

EVAL = "lerobot_avoid_everything.evaluation"


def test_lerobot_eval_runs_a_tiny_checkpoint(tiny_checkpoint, lerobot_cli, tmp_path):
    """LeRobot's own eval, through the run-time guard (`select_action`; on by default, named here)."""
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
            "--policy.guard=true",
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
            "policy_guarded",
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
    for method in ("policy", "policy_guarded", "expert", "octomap_rrtconnect"):
        entry = results["methods"][method]
        assert entry["summary"]["n"] == 2 and len(entry["episodes"]) == 2
        # From depth, every collision of a method that observes is with geometry the cloud shows or only with
        # geometry it does not.
        for e in entry["episodes"] if method != "expert" else []:
            assert not (e["seen_collision"] and e["unseen_collision_only"])
            assert e["sphere_collision"] == (e["seen_collision"] or e["unseen_collision_only"])
        for e in entry["episodes"]:
            assert e["family"] == "cubby" and e["problem_type"]
            if e["reached"]:  # the rollout stops at the step that reaches, within the task's 1 cm
                assert e["steps"] == e["reached_step"] and e["position_error_cm"] < 1.0
    # The dataset's episodes were solved by the expert: the oracle reaches them all without collision.
    expert = results["methods"]["expert"]["summary"]
    assert expert["reached_pct"] == 100.0 and expert["sphere_collision_pct"] == 0.0
    assert results["methods"]["policy"]["summary"]["ms_per_step"] > 0
    # `policy` is the network alone whatever the checkpoint says (its config has the guard on); `policy_guarded`
    # counts the guard's verdicts, and never collides with what the cloud shows.
    assert "guard_changed_step_pct" not in results["methods"]["policy"]["summary"]
    guarded = results["methods"]["policy_guarded"]
    for e in guarded["episodes"]:
        assert e["guard_changed_steps"] + e["guard_held_steps"] <= e["steps"] and not e["seen_collision"]
    assert {"guard_changed_step_pct", "guard_held_step_pct"} <= set(guarded["summary"])
    for name in ("results.md", "success_vs_step.png", "error_histograms.png", "rollout_policy_0.gif"):
        assert (out / name).stat().st_size > 100, name
    assert "octomap_rrtconnect" in (out / "results.md").read_text()
    assert results["methods"]["expert"]["summary"]["plan_found_pct"] == 100.0
    assert sum(results["methods"]["octomap_rrtconnect"]["failures"].values()) == 2  # every problem accounted for


def test_runner_rejects_inconsistent_settings(run_module, tmp_path):
    r = run_module(EVAL, ["--methods", "octomap_rrtconnect", "--obs-type", "scene"], cwd=tmp_path)
    assert r.returncode != 0 and "depth" in r.stderr
    r = run_module(EVAL, ["--methods", "policy"], cwd=tmp_path)
    assert r.returncode != 0 and "--policy-path" in r.stderr


def test_a_wrong_checkpoint_is_refused_before_any_method_runs(tmp_path):
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, evaluate

    act = tmp_path / "act_checkpoint"
    act.mkdir()
    (act / "config.json").write_text(json.dumps({"type": "act"}))
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="holds a 'act' policy"):
        evaluate(
            EvalSettings(methods=("expert", "policy"), policy_path=str(act), family="tabletop", output_dir=str(out))
        )
    with pytest.raises(ValueError, match="does not exist"):
        evaluate(EvalSettings(methods=("policy",), policy_path=str(tmp_path / "nope")))
    assert not out.exists()  # refused before the expert planned anything


def test_each_finished_method_is_written_before_a_later_one_crashes(tiny_checkpoint, tmp_path, monkeypatch):
    from lerobot_avoid_everything.evaluation import runner

    def crash(*args, **kwargs):
        raise RuntimeError("the policy rollout died")

    monkeypatch.setattr(runner, "rollout_policy", crash)
    out = tmp_path / "out"
    s = runner.EvalSettings(
        methods=("expert", "policy"),
        policy_path=str(tiny_checkpoint),
        family="tabletop",
        num_problems=1,
        output_dir=str(out),
    )
    with pytest.raises(RuntimeError, match="died"):
        runner.evaluate(s, progress=lambda _: None)
    kept = json.loads((out / "results.json").read_text())
    assert list(kept["methods"]) == ["expert"] and kept["methods"]["expert"]["summary"]["n"] == 1


def test_bad_splits_and_non_finite_datasets_are_named(cubby_dataset, tmp_path):
    from lerobot_avoid_everything.data.writer import Episode, write_dataset
    from lerobot_avoid_everything.evaluation.runner import EvalSettings, dataset_problems
    from lerobot_avoid_everything.robot import constants as C

    root, _ = cubby_dataset
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    info = json.loads((copy / "meta" / "info.json").read_text())
    total = info["total_episodes"]
    for split, message in ((f"{total}:{total + 3}", "holds episodes"), ("2:2", "an empty split")):
        info["splits"]["test"] = split
        (copy / "meta" / "info.json").write_text(json.dumps(info))
        with pytest.raises(ValueError, match=message):
            dataset_problems(copy, "test")
        with pytest.raises(ValueError, match=message):  # the settings refuse it before anything runs
            EvalSettings(methods=("expert",), dataset_root=str(copy), split="test")

    traj = np.linspace(C.NEUTRAL_CONFIG, C.NEUTRAL_CONFIG + 0.1, 5)
    bad = traj.copy()
    bad[2, 0] = np.inf
    box = np.array([[0.6, 0.0, 0.2, 1, 0, 0, 0, 0.2, 0.2, 0.2]])
    target = np.array([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0])
    episodes = [Episode(t, target, box, np.zeros((0, 9)), "tabletop/x", "test") for t in (traj, bad)]
    write_dataset(tmp_path / "nan", "local/nan", episodes, 18, 40, 16, progress=False)
    with pytest.raises(ValueError, match=r"`action` is not finite at episode 1, frame 1"):
        dataset_problems(tmp_path / "nan", "test")
