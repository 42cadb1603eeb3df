"""Every command module the README shows answers `--help` (the long runs are exercised by the other tests)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
MODULES = sorted(set(re.findall(r"python -m ([a-z_][a-z_.]+)", README)) - {"pytest"})


def test_the_readme_shows_the_main_commands():
    assert {"lerobot_avoid_everything.demo", "lerobot_avoid_everything.evaluation",
            "lerobot_avoid_everything.finetune", "dataset_builders.generate"} <= set(MODULES)  # fmt: skip


@pytest.mark.parametrize("module", MODULES)
def test_readme_command_answers_help(module):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
    r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "usage" in (r.stdout + r.stderr).lower()
