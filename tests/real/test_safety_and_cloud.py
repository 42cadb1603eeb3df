"""The safety layer and the depth-to-cloud pipeline, without an arm."""

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.checkpoints import cpu_checkpoint
from lerobot_avoid_everything.geometry import scene_sdf
from lerobot_avoid_everything.real.cameras import render_depth_frame
from lerobot_avoid_everything.real.cloud import (
    CameraCalibration,
    CloudBuilder,
    depth_to_points_base,
    fit_rigid_transform,
    load_calibrations,
    save_calibrations,
)
from lerobot_avoid_everything.real.safety import StepLimiter, StepLimits, UnsafeCommandError, check_target, limit_step
from lerobot_avoid_everything.robot import constants as C

# A real checkpoint: the reach settings resolve theirs before connecting.
CHECKPOINT = str(cpu_checkpoint())


def test_check_target_refuses_and_names_the_joint():
    q = C.NEUTRAL_CONFIG.copy()
    assert np.array_equal(check_target(q), q)
    with pytest.raises(UnsafeCommandError, match="panda_joint2"):
        check_target(np.where(np.arange(7) == 1, np.inf, q))
    with pytest.raises(UnsafeCommandError, match=r"panda_joint6=3\.9000 not in"):
        check_target(np.where(np.arange(7) == 5, 3.9, q))
    with pytest.raises(UnsafeCommandError, match="shape"):
        check_target(q[:6])
    # A policy's float32 output at a limit lies past it by a rounding: clamped onto the limit, not refused.
    at_limit = np.asarray(C.JOINT_LIMITS_UPPER, dtype=np.float32).astype(np.float64)
    assert (at_limit > C.JOINT_LIMITS_UPPER).any()
    np.testing.assert_array_equal(check_target(at_limit), np.minimum(at_limit, C.JOINT_LIMITS_UPPER))
    with pytest.raises(UnsafeCommandError, match="panda_joint4"):
        check_target(np.where(np.arange(7) == 3, C.JOINT_LIMITS_UPPER[3] + 1e-4, q))


def test_limit_step_bounds_velocity_and_acceleration():
    limits = StepLimits(dt=0.04, speed_fraction=0.5)
    q = (C.JOINT_LIMITS_LOWER + C.JOINT_LIMITS_UPPER) / 2
    target = C.JOINT_LIMITS_UPPER  # ≥ 1.5 rad away on every joint: no tick below reaches it
    # From rest, a far target: the first step is bounded by the acceleration window, and keeps the direction of
    # the target (the motion the guard checked), its most constrained joint at the bound.
    q1 = limit_step(target, q, np.zeros(7), limits)
    direction = (target - q) / np.linalg.norm(target - q)
    assert np.allclose((q1 - q) / np.linalg.norm(q1 - q), direction)
    assert np.all(np.abs(q1 - q) <= limits.max_step_change + 1e-12)
    assert np.isclose((np.abs(q1 - q) / limits.max_step_change).max(), 1.0)
    # Ramp up: the step grows by at most max_step_change per tick and never exceeds max_step.
    steps, last, q_last = [], np.zeros(7), q
    for _ in range(12):
        q_next = limit_step(target, q_last, last / limits.dt, limits)
        last, q_last = q_next - q_last, q_next
        steps.append(last)
    steps = np.array(steps)
    assert np.all(np.abs(steps) <= limits.max_step + 1e-12)
    assert np.all(np.abs(np.diff(steps, axis=0)) <= limits.max_step_change + 1e-12)
    # Cruise along the target's direction, the most constrained joint at the velocity bound.
    assert np.allclose(steps[-1] / np.linalg.norm(steps[-1]), direction)
    assert np.isclose((np.abs(steps[-1]) / limits.max_step).max(), 1.0)
    # A sudden "stay" decelerates at the acceleration bound instead of stopping at once.
    q_stop = limit_step(q_last, q_last, last / limits.dt, limits)
    assert np.allclose(q_stop - q_last, last - limits.max_step_change)


def test_limit_step_stays_inside_joint_limits():
    limits = StepLimits(dt=0.04)
    q = C.JOINT_LIMITS_UPPER - 1e-3
    out = limit_step(q, q, limits.max_velocity, limits)  # moving towards the limit, asked to stop
    assert np.all(out <= C.JOINT_LIMITS_UPPER)


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_burst_of_commands_moves_no_faster_than_the_velocity_bound():
    # 3,534 commands in 150 ms to a far target: the motion is bounded by the time that passed, not the calls.
    limits, clock = StepLimits(dt=0.04, speed_fraction=0.5), _Clock()
    limiter = StepLimiter(limits, C.NEUTRAL_CONFIG, clock)
    target = np.clip(C.NEUTRAL_CONFIG + 1.0, C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER)
    sent = [limiter.q_cmd]
    for _ in range(3534):
        clock.t += 0.15 / 3534
        sent.append(limiter(target))
    sent = np.array(sent)
    speed = np.abs(np.diff(sent, axis=0)).max(axis=0) / (0.15 / 3534)
    assert (speed <= limits.max_velocity * (1 + 1e-6)).all()
    assert (np.abs(sent[-1] - sent[0]) <= limits.max_velocity * 0.15 + 1e-9).all()
    clock.t += 10.0  # a long pause does not store up motion: at most one tick's step
    assert (np.abs(limiter(target) - sent[-1]) <= limits.max_step + 1e-9).all()


def test_a_preview_is_what_the_next_command_sends_and_changes_nothing():
    limits, clock = StepLimits(dt=0.04, speed_fraction=0.5), _Clock()
    limiter = StepLimiter(limits, C.NEUTRAL_CONFIG, clock)
    far = np.clip(C.NEUTRAL_CONFIG + 1.0, C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER)
    for target in (far, far, far, C.NEUTRAL_CONFIG):  # speeding up, then a reversal that must decelerate
        clock.t += 0.03
        state = (limiter.q_cmd.copy(), limiter.velocity.copy(), limiter.t_cmd)
        ahead = limiter.preview(target)
        assert not np.allclose(ahead, target)  # the limits changed it: that is what a check must judge
        np.testing.assert_array_equal(limiter.q_cmd, state[0])
        np.testing.assert_array_equal(limiter.velocity, state[1])
        assert limiter.t_cmd == state[2]
        np.testing.assert_array_equal(limiter(target), ahead)
    with pytest.raises(UnsafeCommandError, match="panda_joint4"):
        limiter.preview(np.where(np.arange(7) == 3, 0.5, C.NEUTRAL_CONFIG))


def test_irregular_command_times_keep_velocity_and_acceleration_bounds():
    limits, clock = StepLimits(dt=0.04, speed_fraction=0.5), _Clock()
    limiter = StepLimiter(limits, C.NEUTRAL_CONFIG, clock)
    rng = np.random.default_rng(0)
    centre = (C.JOINT_LIMITS_LOWER + C.JOINT_LIMITS_UPPER) / 2  # far from both the start and the joint limits
    q, v = limiter.q_cmd, np.zeros(7)
    for k in range(200):
        e = float(rng.uniform(0.001, 0.06))
        clock.t += e
        q_next = limiter(centre if k < 40 else C.NEUTRAL_CONFIG)  # out, then a sudden reversal
        e = min(e, limits.dt)
        v_next = (q_next - q) / e
        assert (np.abs(v_next) <= limits.max_velocity + 1e-6).all()
        assert (np.abs(v_next - v) <= limits.max_acceleration * e + 1e-6).all()
        q, v = q_next, v_next


def test_a_bad_reading_refuses_every_command_and_nothing_non_finite_is_sent():
    limits = StepLimits(dt=0.04)
    with pytest.raises(UnsafeCommandError, match="panda_joint2=nan"):
        StepLimiter(limits, np.where(np.arange(7) == 1, np.nan, C.NEUTRAL_CONFIG))
    clock = _Clock()
    limiter = StepLimiter(limits, C.NEUTRAL_CONFIG, clock)
    past = C.JOINT_LIMITS_UPPER.copy()
    past[5] += 0.3  # a reading 0.3 rad past joint 6's limit (after a hold)
    with pytest.raises(UnsafeCommandError, match="panda_joint6"):
        limiter.reset(past)
    clock.t += 0.04
    with pytest.raises(UnsafeCommandError, match="no valid joint reading"):
        limiter(C.NEUTRAL_CONFIG)
    # Within the tolerance a reading is taken at the limit, and the per-tick bound holds from there.
    near = C.JOINT_LIMITS_UPPER + 0.005
    limiter.reset(near)
    clock.t += 0.04
    sent = limiter(C.NEUTRAL_CONFIG)
    assert np.isfinite(sent).all() and (np.abs(sent - C.JOINT_LIMITS_UPPER) <= limits.max_step + 1e-9).all()


def test_configs_that_switch_safety_off_are_refused():
    from lerobot_avoid_everything.real.config_franka_panda import FrankaPandaConfig

    with pytest.raises(ValueError, match="control_rate_hz"):
        FrankaPandaConfig(control_rate_hz=1e-9)
    with pytest.raises(ValueError, match="max_input_age_s"):
        FrankaPandaConfig(max_input_age_s=float("inf"))


@pytest.mark.parametrize(
    "target, message",
    [
        ([0.5, 0, 0.4, 0, 0, 0, 0], "zero norm"),
        ([0.5, 0, float("nan"), 0, 1, 0, 0], "finite"),
        ([3.0, 0, 0.4, 0, 1, 0, 0], "out of reach"),
        ([0.5, 0, 0.4], "7 numbers"),
    ],
)
def test_reach_checks_its_target_and_rate_before_connecting(target, message):
    from lerobot_avoid_everything.real.reach import ReachConfig

    with pytest.raises(ValueError, match=message):
        ReachConfig(policy_path=CHECKPOINT, target=target)
    with pytest.raises(ValueError, match="rate_hz"):
        ReachConfig(policy_path=CHECKPOINT, target=[0.5, 0, 0.4, 0, 1, 0, 0], rate_hz=0.5)
    ok = ReachConfig(policy_path=CHECKPOINT, target=[0.5, 0, 0.4, 0, 2, 0, 0])
    assert ok.rate_hz == ok.robot.control_rate_hz and ok.target[4] == 1.0  # normalised quaternion


def test_reach_takes_a_joint_goal_instead_of_a_pose():
    from lerobot_avoid_everything.real.reach import ReachConfig
    from lerobot_avoid_everything.task import pose_errors

    goal = list(C.NEUTRAL_CONFIG)
    cfg = ReachConfig(policy_path=CHECKPOINT, goal=goal)
    pos, ori = pose_errors(np.asarray(goal)[None], np.asarray(cfg.target))  # the target is the goal's pose
    assert pos[0] < 1e-6 and ori[0] < 0.05  # arccos near 1 resolves ~0.01° in float64
    with pytest.raises(ValueError, match="--goal joint 4 = 0.5000 rad is outside its limits"):
        ReachConfig(policy_path=CHECKPOINT, goal=[0, 0, 0, 0.5, 0, 1.5, 0])
    with pytest.raises(ValueError, match="--goal needs 7"):
        ReachConfig(policy_path=CHECKPOINT, goal=[0, 0, 0])
    with pytest.raises(ValueError, match="cm and .* deg from --target"):
        ReachConfig(policy_path=CHECKPOINT, goal=goal, target=[0.5, 0, 0.4, 0, 1, 0, 0])


@pytest.fixture(scope="module")
def rendered():
    cub = np.zeros((3, 10))
    cub[0] = [0.6, 0.0, 0.2, 1, 0, 0, 0, 0.3, 0.6, 0.4]  # a box in front of the robot
    cub[1] = [0.0, 0.0, -0.02, 1, 0, 0, 0, 2.0, 2.0, 0.02]  # the floor, below the crop
    cyl = np.zeros((1, 9))
    q = C.NEUTRAL_CONFIG
    depth, calib = render_depth_frame(cub, cyl, q)
    return cub, cyl, q, depth, calib


def test_depth_back_projection_lands_on_the_surfaces(rendered):
    cub, cyl, q, depth, calib = rendered
    builder = CloudBuilder({"front": calib}, robot_margin=0.02)
    points = depth_to_points_base(depth, calib)
    robot = builder.robot_mask(points, q)
    assert robot.sum() > 100  # the camera sees the arm
    sdf = scene_sdf(*(torch.as_tensor(a[None], dtype=torch.float64) for a in (points[~robot], cub, cyl)))[0]
    assert sdf.abs().max() < 0.01  # everything else lies on an obstacle surface (mm quantisation + fit)


def test_cloud_removes_the_robot_and_crops_the_workspace(rendered):
    cub, cyl, q, depth, calib = rendered
    builder = CloudBuilder({"front": calib}, robot_margin=0.02, workspace_min=(-1, -1, 0.005))
    cloud = builder({"front": depth}, q)
    assert cloud.shape == (4096, 3) and cloud.dtype == np.float32
    assert not builder.robot_mask(cloud, q).any()
    assert cloud[:, 2].min() > 0.005  # floor cropped
    sdf = scene_sdf(*(torch.as_tensor(a[None], dtype=torch.float64) for a in (cloud, cub[:1], cyl)))[0]
    assert sdf.abs().max() < 0.01  # only the box is left
    with pytest.raises(KeyError, match="front"):
        builder({"side": depth}, q)


def test_calibration_round_trip_and_fit(tmp_path, rendered):
    *_, calib = rendered
    save_calibrations(tmp_path / "c.json", {"front": calib})
    assert load_calibrations(tmp_path / "c.json")["front"] == calib
    with pytest.raises(ValueError, match="rigid"):
        CameraCalibration(fx=1, fy=1, cx=0, cy=0, T_base_camera=(2 * np.eye(4)).tolist())
    rng = np.random.default_rng(0)
    T = np.asarray(calib.T_base_camera)
    points_camera = rng.uniform(-0.5, 0.5, (8, 3)) + [0, 0, 1.5]
    points_base = points_camera @ T[:3, :3].T + T[:3, 3] + rng.normal(0, 1e-3, (8, 3))
    T_fit, rms = fit_rigid_transform(points_camera, points_base)
    assert np.abs(T_fit - T).max() < 5e-3 and rms < 3e-3
    with pytest.raises(ValueError, match="non-collinear"):
        fit_rigid_transform(np.zeros((3, 3)), np.zeros((3, 3)))


def test_processor_step_is_registered_and_round_trips(tmp_path, rendered):
    from lerobot.processor import RobotProcessorPipeline
    from lerobot.processor.converters import observation_to_transition, transition_to_observation
    from lerobot.processor.pipeline import ProcessorStepRegistry
    from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

    from lerobot_avoid_everything.real.processor import JOINT_KEYS, DepthToCloudProcessorStep

    *_, q, depth, calib = rendered
    save_calibrations(tmp_path / "c.json", {"front": calib})
    assert ProcessorStepRegistry.get("avoid_everything_depth_to_cloud") is DepthToCloudProcessorStep
    pipeline = RobotProcessorPipeline(
        steps=[DepthToCloudProcessorStep(calibration_file=str(tmp_path / "c.json"))],
        to_transition=observation_to_transition,
        to_output=transition_to_observation,
    )
    pipeline.save_pretrained(tmp_path / "pipe")
    loaded = RobotProcessorPipeline.from_pretrained(
        tmp_path / "pipe",
        config_filename=next(p.name for p in (tmp_path / "pipe").glob("*.json")),
        to_transition=observation_to_transition,
        to_output=transition_to_observation,
    )
    raw = {**dict(zip(JOINT_KEYS, q.tolist(), strict=True)), "front": depth}
    out = loaded(raw)
    assert out[OBS_ENV_STATE].shape == (4096, 3) and np.allclose(out[OBS_STATE], q)
    assert "front" not in out
    with pytest.raises(KeyError, match="panda_joint1.pos"):
        loaded({"front": depth})


def test_calibration_command_recovers_the_camera_pose(tmp_path, rendered, run_module):
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    *_, calib = rendered
    T = np.asarray(calib.T_base_camera)
    rng = np.random.default_rng(1)
    qs = rng.uniform(C.JOINT_LIMITS_LOWER * 0.5, C.JOINT_LIMITS_UPPER * 0.5, (10, 7))
    tips = frame_pose(torch.as_tensor(qs))[:, :3, 3].numpy()
    seen = (tips - T[:3, 3]) @ T[:3, :3] + rng.normal(0, 2e-3, tips.shape)  # camera frame, 2 mm noise
    obs = [{"q": q.tolist(), "camera_xyz": p.tolist()} for q, p in zip(qs, seen, strict=True)]
    (tmp_path / "obs.json").write_text(__import__("json").dumps(obs))
    out = tmp_path / "cams.json"
    args = [
        str(tmp_path / "obs.json"),
        "--camera",
        "front",
        "--intrinsics",
        "600",
        "600",
        "320",
        "240",
        "--out",
        str(out),
    ]
    r = run_module("lerobot_avoid_everything.real.calibrate", args)
    assert r.returncode == 0, r.stderr[-2000:]
    fitted = load_calibrations(out)["front"]
    assert np.abs(np.asarray(fitted.T_base_camera) - T).max() < 0.01 and fitted.fx == 600
    assert "RMS residual" in r.stdout
