"""The README's main job runs as a stranger would run it: a clean environment (no DISPLAY, no MUJOCO_GL, no
HF_HUB_OFFLINE), small settings, every stage through to the metrics tables."""

import json
import os
import re
import sys


def test_demo_runs_end_to_end_in_a_clean_environment(tmp_path, killable):
    env = {"HOME": os.environ.get("HOME", str(tmp_path)), "PATH": os.environ.get("PATH", "/usr/bin:/bin")}
    out = tmp_path / "demo"
    r = killable(
        [
            sys.executable,
            "-m",
            "lerobot_avoid_everything.demo",
            "--output-dir",
            str(out),
            "--train-steps",
            "4",
            "--eval-problems",
            "1",
        ],
        env=env,
        timeout=1200,
        cwd=tmp_path,
    )
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    report = json.loads((out / "report.json").read_text())
    for obs_type, baseline in (("scene", "expert"), ("depth", "octomap_rrtconnect")):
        families = report["evaluation"][obs_type]
        guarded = "shipped CPU checkpoint + guard"
        assert {"shipped CPU checkpoint", guarded, baseline} <= set(families["tabletop"])
        assert {"shipped CPU checkpoint", guarded, "4-step run", baseline} <= set(families["cubby"])
        assert "guard_changed_step_pct" in families["cubby"][guarded]["summary"]
    assert "| **policy** |" in r.stdout and "| **policy_guarded** |" in r.stdout  # the metrics tables were printed
    # Success per problem type is printed, before the table of every metric.
    assert re.search(r"\| (neutral-goal|neutral-start|task-oriented) success %", r.stdout)
    assert "success by type" in r.stdout
    assert list(out.glob("eval_depth_shipped_cubby/rollout_*.gif"))  # rendered headless
