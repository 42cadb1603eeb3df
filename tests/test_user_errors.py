"""A user's mistake is one line naming the flag, exit status 2, before any work (issue 28); joint values are real
numbers wherever the arm reads them."""

import json

import numpy as np
import pytest


def _one_line_error(capsys, main, argv: list[str], *expected: str) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for text in expected:
        assert text in err, err
    return err


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--num-scenes", "0"], "--num-scenes must be >= 1"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--workers", "0"], "--workers must be >= 1"),
        (["--ray-address", "auto"], "--ray-address is only used with --ray"),
        (["--margin", "5"], "--margin must be in [0, 0.2)"),
        (["--split", "0.5", "0.5", "0.5"], "--split must be three"),
        (["--max-cylinders", "-2"], "--max-cylinders must be >= 0"),
        (["--goal-rule", "any"], "--goal-rule"),
    ],
)
def test_generate_names_the_flag_before_any_planning(tmp_path, capsys, argv, expected):
    from dataset_builders.generate import main

    _one_line_error(capsys, main, ["--root", str(tmp_path / "ds"), *argv], expected)
    assert not any(tmp_path.iterdir())  # no shards, no lock, nothing


def test_evaluation_checks_numbers_checkpoints_and_hub_ids_before_any_method(tmp_path, capsys):
    from lerobot_avoid_everything.evaluation.__main__ import main

    out = ["--output-dir", str(tmp_path / "eval")]
    _one_line_error(capsys, main, [*out, "--methods", "expert", "--episode-length", "0"], "--episode-length")
    _one_line_error(capsys, main, [*out, "--methods", "expert", "--device", "gpu0"], "--device 'gpu0'")
    _one_line_error(capsys, main, [*out, "--methods", "expert", "--family", "kitchen"], "--family must be one of")
    # A Hub id, offline (the tests' environment): refused before the expert baseline runs.
    _one_line_error(
        capsys, main, [*out, "--methods", "expert", "policy", "--policy-path", "you/missing"], "could not be fetched"
    )
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / "config.json").write_text(json.dumps({"type": "avoid_everything"}))
    _one_line_error(
        capsys,
        main,
        [*out, "--methods", "expert", "policy", "--policy-path", str(tmp_path / "ckpt")],
        "lacks model.safetensors",
    )
    assert not (tmp_path / "eval").exists()


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--validation_rollouts=0"], "--validation_rollouts must be >= 1"),
        (["--validation_rollouts=-1"], "--validation_rollouts must be >= 1"),
        (["--time_budget_s=-5"], "--time_budget_s must be a positive finite number"),
        (["--target_collision_pct=-10"], "--target_collision_pct must be in [0, 100]"),
        (["--dagger.rounds=0"], "--dagger.rounds must be >= 1"),
        (["--steps=abc"], "`steps`: Couldn't parse 'abc'"),
        ([], "pass `--policy.path="),
        (["--policy.path=/no/such/checkpoint"], "--policy.path /no/such/checkpoint does not exist"),
    ],
)
def test_finetune_refuses_a_setting_before_training_and_makes_no_output_folder(tmp_path, run_module, argv, expected):
    out = tmp_path / "run"
    args = ["--dataset.repo_id=local/x", f"--dataset.root={tmp_path / 'data'}", f"--output_dir={out}", *argv]
    r = run_module("lerobot_avoid_everything.finetune", args, timeout=300)
    lines = [line for line in r.stderr.strip().splitlines() if " INFO " not in line and "INFO" not in line[:30]]
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(lines) == 1 and expected in lines[0], r.stderr[-2000:]
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--policy_path=/no/such"], "--policy_path /no/such does not exist"),
        (["--policy_path=you/missing"], "could not be fetched from the Hub"),
        (["--policy_path=x", "--family=kitchen"], "--family must be one of"),
        (["--policy_path=x", "--robot_margin=-1"], "--robot_margin must be in [0, 0.2]"),
        (["--policy_path=x", "--rate_hz=abc"], "--rate_hz: Could not decode"),
    ],
)
def test_reach_names_the_flag_without_a_traceback(run_module, argv, expected):
    r = run_module("lerobot_avoid_everything.real.reach", ["--dry_run=true", *argv], timeout=300)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and expected in err[0], r.stderr[-2000:]


def test_the_other_command_lines_report_one_line(tmp_path, capsys):
    from dataset_builders.convert_reference import main as convert
    from lerobot_avoid_everything.collision.mujoco_validation import main as mujoco_validation
    from lerobot_avoid_everything.demo import main as demo
    from lerobot_avoid_everything.policy.push import main as push
    from lerobot_avoid_everything.real.calibrate import main as calibrate
    from lerobot_avoid_everything.robot.spherize import main as spherize
    from lerobot_avoid_everything.robot.surface_samples import main as surface_samples

    _one_line_error(capsys, demo, ["--train-steps", "0"], "--train-steps must be >= 1")
    _one_line_error(capsys, mujoco_validation, ["--scenes", "0"], "--scenes must be >= 1")
    _one_line_error(capsys, push, [str(tmp_path / "none"), "--repo-id", "you/x"], "does not exist")
    _one_line_error(
        capsys,
        calibrate,
        [str(tmp_path / "obs.json"), "--camera", "c", "--intrinsics", "1", "1", "1", "1", "--out", "x"],
    )
    _one_line_error(capsys, spherize, ["--urdf", str(tmp_path / "none.urdf")], "--urdf")
    _one_line_error(capsys, surface_samples, ["--seed", "-4"], "--seed must be >= 0")
    _one_line_error(capsys, convert, [str(tmp_path / "none.hdf5"), "--root", str(tmp_path / "o")], "no such file")
    _one_line_error(capsys, convert, ["x.hdf5", "--root", "o", "--family", "kitchen"], "--family")
    _one_line_error(capsys, convert, ["x.hdf5", "--root", "o", "--max-joint-step", "0"], "--max-joint-step")
    assert not (tmp_path / "o").exists()


# -- joint values are real numbers -----------------------------------------------------------------------
Q = [0.0, -0.7, 0.0, -2.3, 0.0, 1.5, 0.7]


@pytest.mark.parametrize(
    "bad",
    [
        [1j, *Q[1:]],
        np.array(Q, dtype=complex),
        [True, *Q[1:]],
        np.array([True] * 7),
        ["0.1", *Q[1:]],
        np.array([str(v) for v in Q]),
    ],
    ids=["complex", "complex_array", "bool", "bool_array", "string", "string_array"],
)
def test_a_joint_command_of_anything_but_real_numbers_is_refused(bad):
    from lerobot_avoid_everything.real.franka_panda import _joint_vector
    from lerobot_avoid_everything.real.safety import StepLimiter, StepLimits, UnsafeCommandError, check_target

    with pytest.raises(UnsafeCommandError, match="real numbers|not numbers"):
        check_target(bad)
    limiter = StepLimiter(StepLimits(dt=0.04), q_start=np.asarray(Q))
    with pytest.raises(UnsafeCommandError):
        limiter(bad)
    from lerobot_avoid_everything.real.config_franka_panda import JOINT_KEYS

    action = dict(zip(JOINT_KEYS, list(bad), strict=True))
    with pytest.raises(UnsafeCommandError, match="panda_joint1.pos"):
        _joint_vector(action)


def test_real_numbers_of_any_kind_are_taken():
    import torch

    from lerobot_avoid_everything.real.franka_panda import _joint_vector
    from lerobot_avoid_everything.real.safety import check_target

    for good in (Q, np.asarray(Q, np.float32), torch.tensor(Q), [int(v) if v == 0 else v for v in Q]):
        np.testing.assert_allclose(check_target(good), Q, atol=1e-6)
    from lerobot_avoid_everything.real.config_franka_panda import JOINT_KEYS

    action = {k: np.float32(v) for k, v in zip(JOINT_KEYS, Q, strict=True)}
    np.testing.assert_allclose(_joint_vector(action), Q, atol=1e-6)


@pytest.mark.parametrize("dt", [float("inf"), float("nan"), 0.0, -0.01, 5.0])
def test_step_limits_refuse_a_period_that_would_let_one_command_jump(dt):
    from lerobot_avoid_everything.real.safety import StepLimits

    with pytest.raises(ValueError, match=r"dt must be in \(0, 1.0\] s"):
        StepLimits(dt=dt)
