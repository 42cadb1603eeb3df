"""FrankaPanda against a real protocol peer: franka-sim (MuJoCo behind the Franka network protocol), started in
its own environment on a loopback address, driven by franky exactly as an arm would be."""

import json
import time
from pathlib import Path

import numpy as np
import pytest

from lerobot_avoid_everything.real.cameras import render_depth_frame
from lerobot_avoid_everything.real.cloud import save_calibrations
from lerobot_avoid_everything.real.config_franka_panda import HOME_Q, FrankaPandaConfig
from lerobot_avoid_everything.real.franka_panda import JOINT_KEYS, FrankaPanda
from lerobot_avoid_everything.real.reach import ReachConfig, run
from lerobot_avoid_everything.real.safety import StaleInputError, StepLimits, UnsafeCommandError
from lerobot_avoid_everything.real.sim_peer import FrankaSimPeer
from lerobot_avoid_everything.sim.env import sample_problem

HOST = "127.0.0.3"


@pytest.fixture(scope="module")
def peer():
    with FrankaSimPeer(HOST) as p:
        yield p


@pytest.fixture(scope="module")
def camera_files(tmp_path_factory):
    """A synthetic depth frame of a cubby scene (robot at home) and its calibration, as files."""
    problem = sample_problem("cubby", np.random.default_rng(3))
    depth, calib = render_depth_frame(problem.cuboids, problem.cylinders, np.asarray(HOME_Q))
    root = tmp_path_factory.mktemp("camera")
    np.save(root / "front.npy", depth)
    save_calibrations(root / "cams.json", {"front": calib})
    return root / "front.npy", root / "cams.json", problem


def _config(camera_files, stall_after_s=None, **kw) -> FrankaPandaConfig:
    from lerobot_avoid_everything.real.cameras import ReplayDepthCameraConfig

    depth_file, calib_file, _ = camera_files
    camera = ReplayDepthCameraConfig(depth_file=depth_file, fps=30, stall_after_s=stall_after_s)
    return FrankaPandaConfig(
        id="test_panda", fci_ip=HOST, realtime=False, calibration_file=calib_file, cameras={"front": camera}, **kw
    )


def _run(cfg: ReachConfig, peer: FrankaSimPeer) -> dict:
    """`reach.run`, with the peer's log on any error (what the simulated arm did is otherwise lost with it)."""
    try:
        return run(cfg)
    except Exception as e:
        e.add_note(f"franka-sim's log, last lines:\n{peer.log()[-3000:]}")
        raise


def _settled(robot: FrankaPanda, wait_s: float = 1.5, window_s: float = 0.4) -> float:
    """Largest joint motion (rad) over `window_s` after `wait_s` for the stop to finish (franka-sim runs slower
    than real time on a loaded 2-core machine: 0.6 s was not always enough)."""
    time.sleep(wait_s)
    q0 = robot.joint_positions()
    time.sleep(window_s)
    return float(np.abs(robot.joint_positions() - q0).max())


def test_control_loop_moves_the_arm_within_the_step_limits(peer, camera_files, tiny_checkpoint, tmp_path):
    _, _, problem = camera_files
    # A network whose every step leans the arm back, away from the cubby in front, faster than the step limits
    # allow: the limiter has to act, and the motion is the same on every machine.
    backward = _constant_step_checkpoint(tiny_checkpoint, tmp_path, [0.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0], "back")
    cfg = ReachConfig(
        policy_path=str(backward),
        target=list(problem.target),
        rate_hz=10.0,
        timeout_s=3.0,
        # This test is about motion and step limits; a loaded CI machine can stall one tick past the default
        # 0.2 s watchdog (which then rightly stops the loop: tested below).
        robot=_config(camera_files, control_rate_hz=10.0, max_input_age_s=1.0),
    )
    result = _run(cfg, peer)
    ticks = result["ticks"]
    assert len(ticks) >= 10, result["summary"]
    q = np.array([t["q"] for t in ticks])
    assert np.abs(q[-1] - q[0]).max() > 0.01, ("the arm did not move", result["summary"], peer.log()[-2000:])
    sent = np.array([ticks[0]["q"]] + [t["sent_q"] for t in ticks])
    limits = StepLimits(dt=1 / 10.0, speed_fraction=cfg.robot.dynamics_factor)
    steps = np.diff(sent, axis=0)
    # At most a tick's worth of motion per command (the acceleration bound is timed by the limiter's own clock:
    # tests/real/test_safety_and_cloud.py).
    assert np.all(np.abs(steps) <= limits.max_step + 1e-9), np.abs(steps).max(0)
    assert set(result["summary"]["latency_ms"]) == {"camera", "cloud", "model", "send", "tick"}
    assert result["summary"]["stop_reason"] in ("timeout", "reached")


def test_control_loop_stops_and_holds_when_the_camera_hangs(peer, camera_files, tiny_checkpoint, tmp_path):
    _, _, problem = camera_files
    log = tmp_path / "reach.json"
    cfg = ReachConfig(
        policy_path=str(tiny_checkpoint),
        target=list(problem.target),
        rate_hz=10.0,
        timeout_s=10.0,
        log_file=log,
        go_home=False,  # the peer starts at home; the stall clock starts at connect
        # A bound above a loaded machine's slowest tick, so that it is the hung camera that trips the watchdog.
        robot=_config(camera_files, stall_after_s=1.5, control_rate_hz=10.0, max_input_age_s=0.5),
    )
    result = _run(cfg, peer)
    reason = result["summary"]["stop_reason"]
    assert reason.startswith("refused") and "camera 'front'" in reason, reason
    assert len(result["ticks"]) >= 3 and result["ticks"][-1]["t"] < 3.0  # stopped soon after the stall
    assert json.loads(log.read_text())["summary"]["stop_reason"] == reason


def test_nan_and_stale_inputs_are_refused_and_the_arm_held(peer, camera_files):
    from lerobot.robots.utils import make_robot_from_config

    robot = make_robot_from_config(_config(camera_files, control_rate_hz=25.0))  # LeRobot's own factory
    assert isinstance(robot, FrankaPanda) and set(robot.cameras) == {"front"}
    robot.connect()
    try:
        assert set(robot.get_observation()) == {*JOINT_KEYS, "front"}
        for _ in range(10):  # get the arm moving so that holding is observable
            obs = robot.get_observation()
            robot.send_action({k: obs[k] + (0.2 if k == JOINT_KEYS[0] else 0.0) for k in JOINT_KEYS})
            time.sleep(0.04)
        with pytest.raises(UnsafeCommandError, match="not finite"):
            robot.send_action({**{k: obs[k] for k in JOINT_KEYS}, JOINT_KEYS[3]: float("nan")})
        assert _settled(robot) < 1e-3

        obs = robot.get_observation()
        with pytest.raises(UnsafeCommandError, match="panda_joint4=0.5000 not in"):
            robot.send_action({**{k: obs[k] for k in JOINT_KEYS}, JOINT_KEYS[3]: 0.5})

        robot.cameras["front"].stall()
        time.sleep(0.3)
        obs = robot.get_observation()  # fresh joints, old depth frame
        with pytest.raises(StaleInputError, match="camera 'front'"):
            robot.send_action({k: obs[k] + (0.2 if k == JOINT_KEYS[0] else 0.0) for k in JOINT_KEYS})
        assert _settled(robot) < 1e-3
        with pytest.raises(UnsafeCommandError, match="panda_joint7.pos"):
            robot.send_action({k: obs[k] for k in JOINT_KEYS[:6]})
        with pytest.raises(UnsafeCommandError, match="panda_joint3.pos.*not a real number"):
            robot.send_action({**{k: obs[k] for k in JOINT_KEYS}, JOINT_KEYS[2]: "fast"})
        assert _settled(robot) < 1e-3
    finally:
        robot.disconnect()
    assert not robot.is_connected


def test_an_action_computed_from_an_old_observation_is_refused(peer, camera_files):
    robot = FrankaPanda(_config(camera_files, max_input_age_s=0.1))
    robot.connect()
    try:
        obs = robot.get_observation()
        time.sleep(0.2)  # a slow policy
        with pytest.raises(StaleInputError, match="observation behind this action"):
            robot.send_action({k: obs[k] for k in JOINT_KEYS})
    finally:
        robot.disconnect()


def test_dry_run_drives_the_mujoco_env(tiny_checkpoint, run_module, tmp_path):
    log = tmp_path / "reach.json"
    r = run_module(
        "lerobot_avoid_everything.real.reach",
        [f"--policy_path={tiny_checkpoint}", "--dry_run=true", "--timeout_s=2", "--rate_hz=10", f"--log_file={log}"],
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "ticks" in r.stdout and "model" in r.stdout
    result = json.loads(log.read_text())
    ticks = result["ticks"]
    assert len(ticks) >= 3 and all(t["cloud_ms"] > 0 for t in ticks)
    # The goal configuration was chosen once, from the first tick's joints and cloud, and reaches the target.
    from lerobot_avoid_everything.task import is_reached, pose_errors

    goal = np.asarray(result["goal"])
    pos, ori = pose_errors(goal[None], np.asarray(result["target"]))
    assert is_reached(pos[0], ori[0])


def _bound_addresses(pid: int) -> set[str]:
    """IPv4 addresses the process's TCP/UDP sockets are bound to (from /proc)."""
    import os
    import socket
    import struct

    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        target = os.readlink(f"/proc/{pid}/fd/{fd}")
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    addresses = set()
    for table in ("tcp", "udp"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                addresses.add(socket.inet_ntoa(struct.pack("<I", int(fields[1].split(":")[0], 16))))
    return addresses


def test_the_peer_binds_only_its_loopback_address(peer, camera_files):
    robot = FrankaPanda(_config(camera_files))
    robot.connect()  # the state stream's UDP socket exists once a client is connected
    try:
        time.sleep(0.3)
        assert _bound_addresses(peer.process.pid) == {HOST}
    finally:
        robot.disconnect()


def _constant_step_checkpoint(tiny_checkpoint, root: Path, step, name: str) -> Path:
    """The tiny checkpoint with its head reduced to a bias: every call steps the arm by the same normalised joint
    step `step`, whatever the trained weights (they differ from machine to machine) and whatever it observes."""
    import shutil

    import torch
    from safetensors.torch import load_file, save_file

    out = root / name
    shutil.copytree(tiny_checkpoint, out)
    weights = load_file(out / "model.safetensors")
    weights["model.head.weight"] = torch.zeros_like(weights["model.head.weight"])
    weights["model.head.bias"] = torch.tensor(step, dtype=weights["model.head.bias"].dtype)
    save_file(weights, out / "model.safetensors")
    return out


def _leaning_checkpoint(tiny_checkpoint, root: Path) -> Path:
    """Every step leans the arm forward and down (joints 2 and 4)."""
    return _constant_step_checkpoint(tiny_checkpoint, root, [0.0, 2.0, 0.0, 1.0, 0.0, 0.0, 0.0], "leaning")


def test_a_guarded_reach_never_commands_the_arm_into_what_the_camera_shows(peer, tiny_checkpoint, tmp_path):
    """franka-sim, a replayed depth frame of a box in front of the arm, a network that drives into it: without
    the guard a command enters what the camera shows; with it (the default) none does, and the guard's verdicts
    are logged per tick."""
    import torch

    from lerobot_avoid_everything.collision.guard import clearances, observed_obstacles
    from lerobot_avoid_everything.real.cameras import ReplayDepthCameraConfig
    from lerobot_avoid_everything.real.processor import DepthToCloudProcessorStep
    from lerobot_avoid_everything.real.reach import goal_pose
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    home = np.asarray(HOME_Q)
    lean = home + np.array([0.0, 0.5, 0.0, 0.3, 0.0, 0.0, 0.0])
    hand = frame_pose(torch.as_tensor(lean)[None])[0, :3, 3].numpy()
    cuboids = np.zeros((40, 10))
    cuboids[0] = [*hand, 1, 0, 0, 0, 0.12, 0.4, 0.12]
    depth, calib = render_depth_frame(cuboids, np.zeros((16, 9)), home)
    np.save(tmp_path / "front.npy", depth)
    save_calibrations(tmp_path / "cams.json", {"front": calib})
    checkpoint = _leaning_checkpoint(tiny_checkpoint, tmp_path)

    def reach(guard: bool) -> dict:
        camera = ReplayDepthCameraConfig(depth_file=tmp_path / "front.npy", fps=30)
        robot = FrankaPandaConfig(
            id="test_panda",
            fci_ip=HOST,
            realtime=False,
            calibration_file=tmp_path / "cams.json",
            cameras={"front": camera},
            control_rate_hz=10.0,
            max_input_age_s=1.0,
        )
        cfg = ReachConfig(
            policy_path=str(checkpoint),
            target=goal_pose(home + np.array([1.0, 0, 0, 0, 0, 0, 0])),
            rate_hz=10.0,
            timeout_s=4.0,
            go_home=True,
            guard=guard,
            robot=robot,
            log_file=tmp_path / f"guard_{guard}.json",
        )
        return _run(cfg, peer)

    def entered(ticks) -> list[float]:
        """Per tick, the commanded configuration's clearance to that tick's cloud (sphere model), m: the loop's
        cloud pipeline rebuilt, drawing its samples in the same order."""
        to_cloud = DepthToCloudProcessorStep(calibration_file=str(tmp_path / "cams.json"))
        out = []
        for t in ticks:
            obs = dict(zip(JOINT_KEYS, t["q"], strict=True))
            cloud = to_cloud.observation({**obs, "front": depth})["observation.environment_state"]
            out.append(clearances(np.asarray(t["sent_q"]), observed_obstacles(cloud=cloud))[0])
        return out

    unguarded = reach(False)
    assert min(entered(unguarded["ticks"])) < 0.0, "the network never drove into the box: the test shows nothing"
    assert all(t["guard"] is None for t in unguarded["ticks"])
    guarded = reach(True)
    ticks = guarded["ticks"]
    assert len(ticks) >= 10, guarded["summary"]
    clearance = entered(ticks)
    worst = int(np.argmin(clearance))
    assert clearance[worst] >= 0.0, (clearance[worst], ticks[worst], peer.log()[-2000:])
    assert any(t["guard"] != "clear" for t in ticks)  # it acted
    assert all(t["guard_reason"] for t in ticks if t["guard"] == "held")
    assert guarded["summary"]["guard"] and json.loads((tmp_path / "guard_True.json").read_text())["ticks"]


def test_the_reach_loop_stops_after_the_guard_held_the_arm_for_max_held_ticks(tiny_checkpoint, tmp_path):
    """Dry run (MuJoCo), a network leaning into the cubby and a guard margin no step can keep: once the arm is
    within the margin of what the camera shows every tick is held, with its reason in the log, and the loop stops
    after `max_held_ticks` of them with a one-line reason."""
    from lerobot_avoid_everything.real.reach import DryRunSession, PolicyStep, control_loop

    # Seed 5 starts the arm facing the cubby, so the lean drives into it.
    cfg = ReachConfig(policy_path=str(tiny_checkpoint), dry_run=True, family="cubby", seed=5, rate_hz=10.0)
    policy = PolicyStep(str(_leaning_checkpoint(tiny_checkpoint, tmp_path)), guard=True)
    policy.policy.config.guard_cloud_margin = 0.2  # nearer than 20 cm to anything seen: no step may go nearer
    session = DryRunSession(cfg)
    ticks: list[dict] = []
    try:
        reason = control_loop(session, policy, cfg.rate_hz, timeout_s=20.0, ticks=ticks, max_held_ticks=3)
    finally:
        session.close()
    assert reason.startswith("held: the guard held the arm for 3 ticks in a row") and "\n" not in reason, reason
    held = [t for t in ticks if t["guard"] == "held"]
    assert len(held) >= 3 and all(t["guard_reason"] for t in held)
    assert [t["guard"] for t in ticks[-3:]] == ["held"] * 3
    # Held by the guard, or by the check of what the limiter would send: either way the arm stops where it is.
    np.testing.assert_allclose(ticks[-1]["sent_q"], ticks[-1]["q"], atol=1e-6)


def test_a_joint_reading_past_its_limit_stops_the_loop_before_any_command(tiny_checkpoint):
    """Dry run (MuJoCo) with joint 5 read 0.09 rad past its limit (an arm pushed past a stop, a bad encoder): the
    loop stops at once with the joint named, nothing sent, instead of the policy's batch check crashing it."""
    from lerobot_avoid_everything.real.reach import DryRunSession, PolicyStep, control_loop

    cfg = ReachConfig(policy_path=str(tiny_checkpoint), dry_run=True, family="cubby", seed=2, rate_hz=10.0)
    policy = PolicyStep(str(tiny_checkpoint), guard=True)
    session = DryRunSession(cfg)
    ticks: list[dict] = []
    try:
        q_start = session.limiter.q_cmd.copy()
        session.env.data.qpos[4] = -2.99
        reason = control_loop(session, policy, cfg.rate_hz, timeout_s=5.0, ticks=ticks)
        q_cmd = session.limiter.q_cmd.copy()
    finally:
        session.close()
    assert reason.startswith("refused: joint reading outside the joint limits: panda_joint5=-2.9900"), reason
    assert ticks == []
    np.testing.assert_array_equal(q_cmd, q_start)  # nothing was sent
