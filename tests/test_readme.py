"""Every command module the README shows answers `--help` (the long runs are exercised by the other tests)."""

import re
from pathlib import Path

import pytest

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
MODULES = sorted(set(re.findall(r"python -m ([a-z_][a-z_.]+)", README)) - {"pytest"})


def test_the_readme_shows_the_main_commands():
    assert {
        "lerobot_avoid_everything.demo",
        "lerobot_avoid_everything.evaluation",
        "lerobot_avoid_everything.finetune",
        "dataset_builders.generate",
    } <= set(MODULES)


@pytest.mark.parametrize("module", MODULES)
def test_readme_command_answers_help(module, run_module):
    r = run_module(module, ["--help"], timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "usage" in (r.stdout + r.stderr).lower()
