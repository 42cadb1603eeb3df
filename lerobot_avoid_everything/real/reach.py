"""Reach a target pose with the policy in a fixed-rate reactive loop, on the arm or (`--dry_run=true`) in MuJoCo.

    python -m lerobot_avoid_everything.real.reach --policy_path=outputs/train/cpu/checkpoints/last/pretrained_model \
        --target="[0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0]" --robot.fci_ip=172.16.0.2 \
        --robot.cameras="{front: {type: intelrealsense, serial_number_or_name: '123', width: 640, height: 480, fps: 30, use_depth: true, use_rgb: false}}" \
        --robot.calibration_file=cams.json
    python -m lerobot_avoid_everything.real.reach --policy_path=... --dry_run=true --family=cubby

The goal configuration (the one IK solution of the target the policy is handed, `task.choose_goal`) is chosen
once, on the first tick, from the joints and the camera's cloud then (or given: `--goal`). Each tick (`rate_hz`,
the paper ran ~25 Hz): read joints and the newest depth frames (camera), build the obstacle cloud
(`DepthToCloudProcessorStep`), run the policy (model) through the run-time guard against that tick's cloud
(`--guard`, on by default: the command is moved out of what the camera shows, or the arm held), send its next
configuration through the robot's safety layer (send; with the guard on, the configuration that layer's step limits
would send is judged by the guard's rule first, and the arm stopped instead where it is not clear); then wait for
the next tick. The per-tick latency of each
stage and the guard's verdict are logged and summarised; the loop stops when the gripper reaches the target
(1 cm, 15°, the paper's success thresholds), at `timeout_s`, when the safety layer refuses a command or a joint
reading (the arm is then held), or when the guard has held the arm for `max_held_ticks` ticks in a row (nothing
clear near what the policy asks for). The per-tick log is written on every exit. The dry run renders the depth
camera of a MuJoCo scene every tick and applies the same cloud pipeline and the same safety checks to a simulated
arm.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_avoid_everything.collision.guard import HELD
from lerobot_avoid_everything.contract import OBS_GOAL, OBS_TARGET
from lerobot_avoid_everything.real.config_franka_panda import FrankaPandaConfig
from lerobot_avoid_everything.real.safety import (
    StaleInputError,
    StepLimiter,
    StepLimits,
    UnsafeCommandError,
    check_reading,
    real_joint_array,
)
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.task import (
    NoAdmissibleGoalError,
    choose_goal,
    goal_candidates,
    is_reached,
    observed_checker,
    pose_errors,
)

logger = logging.getLogger(__name__)
STAGES = ("camera", "cloud", "model", "send")


MAX_RATE_HZ = 1000.0  # franky's own control rate: no tick can be shorter


@dataclass
class ReachConfig:
    policy_path: str = ""
    # Target gripper pose in the base frame: x y z (m) + quaternion w x y z. Dry run: the scene's own target.
    target: list[float] | None = None
    # A joint goal (7 rad) the user already has, instead of the rule's choice; with no --target, its gripper
    # pose is the target.
    goal: list[float] | None = None
    rate_hz: float | None = None  # default: the robot's control_rate_hz, which the safety limits are derived for
    timeout_s: float = 20.0
    device: str = "cpu"
    go_home: bool = True  # move to robot.home_q first (point-to-point, franky's trajectory)
    robot: FrankaPandaConfig = field(default_factory=FrankaPandaConfig)
    # Cloud (DepthToCloudProcessorStep): workspace crop and robot self-filter margin.
    workspace_min: tuple[float, float, float] = (-1.0, -1.0, -0.05)
    workspace_max: tuple[float, float, float] = (1.5, 1.0, 1.5)
    robot_margin: float = 0.03
    # Dry run in MuJoCo (no arm, no camera): a scene of `family` drawn with `seed`.
    dry_run: bool = False
    family: str = "cubby"
    seed: int = 0
    log_file: Path | None = None
    # The run-time guard (`collision.guard`) on every command, against the camera's cloud of that tick; off, the
    # network's command goes straight to the safety layer. The cloud loses every point within `robot_margin` of the
    # arm (its self-filter), so the guard keeps `robot_margin` plus the policy's own cloud margin from what is
    # left: an obstacle is never hidden by the filter before the arm has stopped short of it.
    guard: bool = True
    # Ticks in a row the guard may hold the arm before the loop stops: 25 is one second at 25 Hz.
    max_held_ticks: int = 25

    def __post_init__(self):
        if not self.policy_path:
            raise ValueError("--policy_path is required (a checkpoint's pretrained_model folder or a Hub id)")
        if not (isinstance(self.max_held_ticks, int) and self.max_held_ticks >= 1):
            raise ValueError(f"--max_held_ticks must be a whole number >= 1, got {self.max_held_ticks!r}")
        self._check_target_and_goal()
        if self.rate_hz is None:
            self.rate_hz = self.robot.control_rate_hz
        if not 1 <= self.rate_hz <= MAX_RATE_HZ or not 0 < self.timeout_s < float("inf"):
            raise ValueError(
                f"--rate_hz must be in [1, {MAX_RATE_HZ:g}] Hz and --timeout_s positive and finite, got"
                f" {self.rate_hz}, {self.timeout_s}"
            )
        self._check_scene_settings()
        from lerobot_avoid_everything._resources import check_device, check_output_file, check_rendering

        check_device(self.device, "device")
        if self.dry_run:  # the dry run renders the env's depth camera every tick
            check_rendering()
        if self.log_file is not None:  # before connecting: a bad path would lose the run's log at its end
            self.log_file = check_output_file(self.log_file, "log_file")
        from lerobot_avoid_everything.policy.loading import resolve_checkpoint

        self.policy_path = resolve_checkpoint(self.policy_path)
        if not self.dry_run and self.rate_hz != self.robot.control_rate_hz:
            raise ValueError(
                f"--rate_hz {self.rate_hz} differs from --robot.control_rate_hz {self.robot.control_rate_hz}, the"
                " rate the arm's safety limits are derived for: set one of them"
            )

    def _check_scene_settings(self) -> None:
        from lerobot_avoid_everything.scenes.families import FAMILIES

        if self.family not in FAMILIES:
            raise ValueError(f"--family must be one of {tuple(FAMILIES)}, got {self.family!r}")
        if self.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {self.seed}")
        lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
        if (
            lo.shape != (3,)
            or hi.shape != (3,)
            or not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo < hi).all())
        ):
            raise ValueError(
                f"--workspace_min {list(self.workspace_min)} must be below --workspace_max {list(self.workspace_max)}"
                " on each of x, y, z (finite, m)"
            )
        if not 0 <= self.robot_margin <= 0.2:
            raise ValueError(f"--robot_margin must be in [0, 0.2] m, got {self.robot_margin}")

    def _check_target_and_goal(self) -> None:
        """`--target` and `--goal` checked (and normalised) before connecting: one of them on the arm, and a goal
        given with a target must reach it."""
        if self.goal is not None:
            self.goal = check_reach_goal(self.goal)
            if self.target is None:
                self.target = goal_pose(self.goal)
        if self.target is None and not self.dry_run:
            raise ValueError("--target (x y z qw qx qy qz in the base frame) or --goal (7 joints, rad) is required")
        if self.target is not None:
            self.target = check_reach_target(self.target)
        if self.goal is not None:
            pos, ori = pose_errors(np.asarray(self.goal)[None], np.asarray(self.target))
            if not is_reached(pos[0], ori[0]):
                raise ValueError(
                    f"--goal {self.goal} puts the gripper {pos[0] * 100:.1f} cm and {ori[0]:.1f} deg from --target:"
                    " give one of them, or a goal that reaches the target"
                )


def _real_values(values, flag: str) -> np.ndarray:
    """`values` as a flat float64 array if they are real numbers (not bools, strings or complex numbers);
    else `ValueError` naming `flag`."""
    try:
        return real_joint_array(values, flag).reshape(-1)
    except UnsafeCommandError as exc:
        raise ValueError(str(exc).replace(f"joint {flag}", flag)) from None


def check_reach_goal(goal) -> list[float]:
    """`--goal` as 7 finite joint positions inside the joint limits; else `ValueError` naming the joint."""
    g = _real_values(goal, "--goal")
    if g.shape != (7,) or not np.isfinite(g).all():
        raise ValueError(f"--goal needs 7 finite joint positions (rad), got {np.asarray(goal).tolist()}")
    outside = np.flatnonzero((g < C.JOINT_LIMITS_LOWER) | (g > C.JOINT_LIMITS_UPPER))
    if len(outside):
        j = int(outside[0])
        raise ValueError(
            f"--goal joint {j + 1} = {g[j]:.4f} rad is outside its limits"
            f" [{C.JOINT_LIMITS_LOWER[j]:.4f}, {C.JOINT_LIMITS_UPPER[j]:.4f}]"
        )
    return g.tolist()


def goal_pose(goal) -> list[float]:
    """The `right_gripper` pose (x y z qw qx qy qz) of a joint configuration."""
    import torch

    from lerobot_avoid_everything.robot.kinematics import frame_pose
    from lerobot_avoid_everything.scenes.base import pose_to_vector

    return pose_to_vector(frame_pose(torch.as_tensor(goal, dtype=torch.float64)[None])[0].numpy()).tolist()


def check_reach_target(target) -> list[float]:
    """`--target` as 7 floats (x y z, unit quaternion w x y z) if finite, of non-zero quaternion and reachable
    (an IK solution the goal rule may choose, `task.goal_candidates`); else `ValueError` naming what is wrong.
    Checked before connecting."""
    t = _real_values(target, "--target")
    if t.shape != (7,):
        raise ValueError(f"--target needs 7 numbers (x y z qw qx qy qz), got {t.size}")
    if not np.isfinite(t).all():
        raise ValueError(f"--target must be finite, got {t.tolist()}")
    norm = np.linalg.norm(t[3:])
    if norm < 1e-6:
        raise ValueError(f"--target's quaternion (qw qx qy qz) {t[3:].tolist()} has zero norm: no orientation")
    t[3:] /= norm
    if len(goal_candidates(t)) == 0:
        raise ValueError(
            f"--target {t.tolist()} is out of reach: no IK solution inside 95 % of the joint range, so no goal"
            " configuration can be chosen for it"
        )
    return t.tolist()


class PolicyStep:
    """One policy call: `(q, cloud, target, goal) -> next configuration (7,)`, on the checkpoint's own processors,
    through the run-time guard with `guard` (its verdict in `self.verdict`, a `collision.guard.GuardResult`)."""

    def __init__(self, policy_path: str, device: str = "cpu", guard: bool = True, robot_margin: float = 0.0):
        from lerobot_avoid_everything.policy.loading import load_policy

        self.policy, self.pre, self.post = load_policy(policy_path, device, guard=guard)
        self.policy.config.guard_cloud_margin += robot_margin
        self.verdict = None
        if guard:
            from lerobot_avoid_everything.collision.guard import warm_up

            warm_up()
        # One call before the loop: the first pays for JIT compilation (numba ball query) and allocator warm-up,
        # hundreds of ms that would otherwise trip the watchdog on the first tick.
        rng = np.random.default_rng(0)
        self(C.NEUTRAL_CONFIG, rng.uniform(-1, 1, (4096, 3)), np.array([0.5, 0, 0.4, 0, 1, 0, 0]), C.NEUTRAL_CONFIG)
        self.policy.reset()

    def __call__(self, q: np.ndarray, cloud: np.ndarray, target: np.ndarray, goal: np.ndarray) -> np.ndarray:
        import torch
        from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

        batch = {
            OBS_STATE: torch.as_tensor(q, dtype=torch.float32)[None],
            OBS_TARGET: torch.as_tensor(target, dtype=torch.float32)[None],
            OBS_GOAL: torch.as_tensor(goal, dtype=torch.float32)[None],
            OBS_ENV_STATE: torch.as_tensor(cloud, dtype=torch.float32)[None],
        }
        with torch.inference_mode():
            action = self.post(self.policy.select_action(self.pre(batch)))
        self.verdict = self.policy.guard_results[0] if self.policy.guard_results else None
        return action[0].double().cpu().numpy()

    def unclear(self, q: np.ndarray, q_send: np.ndarray, cloud: np.ndarray) -> str:
        """Empty when the motion from `q` to `q_send` is clear of `cloud` by the guard's own rule and margin, else
        why it is not."""
        from lerobot_avoid_everything.collision.guard import CLEAR, guard, observed_obstacles

        result = guard(q, q_send, observed_obstacles(cloud=cloud, margin=self.policy.config.guard_cloud_margin))
        return "" if result.status == CLEAR else result.reason or "not clear of what the camera shows"


class ArmSession:
    """The arm: `FrankaPanda` + the registered depth-to-cloud step."""

    def __init__(self, cfg: ReachConfig):
        from lerobot_avoid_everything.real.franka_panda import FrankaPanda
        from lerobot_avoid_everything.real.processor import JOINT_KEYS, DepthToCloudProcessorStep

        if cfg.robot.calibration_file is None:
            raise ValueError("--robot.calibration_file is required: the policy needs the camera's cloud")
        self.keys = JOINT_KEYS
        self.robot = FrankaPanda(cfg.robot)
        self.to_cloud = DepthToCloudProcessorStep(
            calibration_file=str(cfg.robot.calibration_file),
            workspace_min=cfg.workspace_min,
            workspace_max=cfg.workspace_max,
            robot_margin=cfg.robot_margin,
        )
        self.robot.connect()
        try:
            if cfg.go_home:
                self.robot.move_to(np.asarray(cfg.robot.home_q))
        except BaseException:
            self.robot.disconnect()
            raise
        self.target = np.asarray(cfg.target, dtype=np.float64)
        self.goal = None if cfg.goal is None else np.asarray(cfg.goal, dtype=np.float64)  # else chosen on tick 1

    def observe(self) -> tuple[np.ndarray, np.ndarray, float]:
        t0 = time.perf_counter()
        obs = self.robot.get_observation()
        t1 = time.perf_counter()
        from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

        out = self.to_cloud.observation(obs)
        return out[OBS_STATE].astype(np.float64), out[OBS_ENV_STATE], t1 - t0

    def preview(self, q_next: np.ndarray) -> np.ndarray:
        ahead = self.robot.preview_action(dict(zip(self.keys, q_next.tolist(), strict=True)))
        return np.array([ahead[k] for k in self.keys])

    def send(self, q_next: np.ndarray) -> np.ndarray:
        sent = self.robot.send_action(dict(zip(self.keys, q_next.tolist(), strict=True)))
        return np.array([sent[k] for k in self.keys])

    def hold(self) -> None:
        self.robot.hold()

    def close(self) -> None:
        self.robot.disconnect()


class DryRunSession:
    """MuJoCo instead of the arm: the env's scene and depth camera, rendered every tick, the same cloud pipeline
    and the same safety checks (`safety.StepLimiter`) in front of the simulated servos."""

    def __init__(self, cfg: ReachConfig):
        from lerobot_avoid_everything.real.cameras import MujocoDepthRenderer
        from lerobot_avoid_everything.real.cloud import CloudBuilder
        from lerobot_avoid_everything.sim.env import AvoidEverythingEnv
        from lerobot_avoid_everything.sim.model import DEPTH_CAMERA

        self.env = AvoidEverythingEnv(task=cfg.family, obs_type="depth", fps=round(cfg.rate_hz))
        obs, _ = self.env.reset(seed=cfg.seed)
        self.target = np.asarray(cfg.target if cfg.target is not None else obs["target"], dtype=np.float64)
        self.goal = None if cfg.goal is None else np.asarray(cfg.goal, dtype=np.float64)  # else chosen on tick 1
        self.camera = MujocoDepthRenderer(self.env.model, DEPTH_CAMERA)
        calib = self.camera.calibration(self.env.data)
        self.to_cloud = CloudBuilder(
            {"depth": calib},
            workspace_min=cfg.workspace_min,
            workspace_max=cfg.workspace_max,
            robot_margin=cfg.robot_margin,
            seed=cfg.seed,
        )
        limits = StepLimits(dt=1.0 / cfg.rate_hz, speed_fraction=cfg.robot.dynamics_factor)
        self.limiter = StepLimiter(limits, self.env.data.qpos[:7])

    def observe(self) -> tuple[np.ndarray, np.ndarray, float]:
        t0 = time.perf_counter()
        q = self.env.data.qpos[:7].copy()
        depth = self.camera.render(self.env.data)
        t1 = time.perf_counter()
        return q, self.to_cloud({"depth": depth}, q), t1 - t0

    def preview(self, q_next: np.ndarray) -> np.ndarray:
        return self.limiter.preview(q_next)

    def send(self, q_next: np.ndarray) -> np.ndarray:
        q_send = self.limiter(q_next)
        self.env.step(q_send)
        return q_send

    def hold(self) -> None:
        """The simulated servos keep their last target; the next command starts from rest at the reading."""
        self.limiter.reset(self.env.data.qpos[:7])

    def close(self) -> None:
        self.camera.close()
        self.env.close()


def _send_judged(session, policy: PolicyStep, q, q_next, cloud, status, reason) -> tuple[np.ndarray, str, str]:
    """Send `q_next`, or with the guard on (`status` not None) hold the arm where the configuration the step
    limiter would send is not clear: `(sent, status, reason)`, the reading sent when held.

    The guard judged the motion from the reading to `q_next`, but the limiter steps from its last command, which
    differs where the arm lags its commands or a joint has to decelerate."""
    ahead = session.preview(q_next) if status is not None else q_next
    unclear = "" if np.abs(ahead - q_next).max() <= 1e-9 else policy.unclear(q, ahead, cloud)
    if not unclear:
        return session.send(q_next), status, reason
    session.hold()
    return q, HELD, f"the step limiter would send {np.round(ahead, 3).tolist()}, {unclear}"


def control_loop(
    session, policy: PolicyStep, rate_hz: float, timeout_s: float, ticks: list[dict], max_held_ticks: int = 25
) -> str:
    """Run ticks until reached, timeout, a refused command or joint reading (the arm is then held) or
    `max_held_ticks` ticks in a row that the guard held; appends one record per tick to `ticks` (so a crash keeps
    the finished ones) and returns why it stopped. Without a `session.goal`, the rule chooses it on the first tick
    from the joints and the cloud (`task.choose_goal`), once for the reach; a target with no admissible goal stops
    the loop before any command is sent."""
    period = 1.0 / rate_hz
    held = 0
    start = next_tick = time.perf_counter()
    while time.perf_counter() - start < timeout_s:
        t0 = time.perf_counter()
        q, cloud, camera_s = session.observe()
        try:
            # The limiter's own rule for a reading; past it the policy would refuse the batch with a ValueError.
            check_reading(q)
        except UnsafeCommandError as e:
            logger.error("bad joint reading, nothing sent: %s", e)
            return f"refused: {e}"
        if session.goal is None:
            try:
                session.goal = choose_goal(session.target, q, observed_checker(cloud=cloud))
            except NoAdmissibleGoalError as e:
                logger.error("no goal configuration, nothing sent: %s", e)
                return f"no_admissible_goal: {e}"
        t1 = time.perf_counter()
        q_next = policy(q, cloud, session.target, session.goal)
        t2 = time.perf_counter()
        status, reason = (None, None) if policy.verdict is None else (policy.verdict.status, policy.verdict.reason)
        try:
            sent, status, reason = _send_judged(session, policy, q, q_next, cloud, status, reason)
        except (UnsafeCommandError, StaleInputError) as e:
            logger.error("command refused, arm held: %s", e)
            return f"refused: {e}"
        t3 = time.perf_counter()
        held = held + 1 if status == HELD else 0
        if held:
            logger.warning("tick %d: the guard held the arm: %s", len(ticks), reason)
        pos, ori = pose_errors(q[None], session.target)
        ticks.append(
            {
                "t": t0 - start,
                "camera_ms": camera_s * 1e3,
                "cloud_ms": (t1 - t0 - camera_s) * 1e3,
                "model_ms": (t2 - t1) * 1e3,
                "send_ms": (t3 - t2) * 1e3,
                "tick_ms": (t3 - t0) * 1e3,
                "q": q.tolist(),
                "policy_q": q_next.tolist(),
                "sent_q": sent.tolist(),
                "position_error_m": float(pos[0]),
                "orientation_error_deg": float(ori[0]),
                "guard": status,
                "guard_reason": reason,
            }
        )
        if is_reached(pos[0], ori[0]):
            return "reached"
        if held >= max_held_ticks:
            return f"held: the guard held the arm for {held} ticks in a row ({reason})"
        next_tick += period
        sleep = next_tick - time.perf_counter()
        if sleep > 0:
            time.sleep(sleep)
        else:
            next_tick = time.perf_counter()  # late: start the next tick now rather than bursting to catch up
    return "timeout"


def summarize(ticks: list[dict], rate_hz: float, stop_reason: str) -> dict:
    reached = stop_reason == "reached"
    if not ticks:
        return {"ticks": 0, "reached": reached, "stop_reason": stop_reason}
    verdicts = [t.get("guard") for t in ticks]
    lat = {s: np.array([t[f"{s}_ms"] for t in ticks]) for s in (*STAGES, "tick")}
    duration = ticks[-1]["t"] + ticks[-1]["tick_ms"] / 1e3
    return {
        "ticks": len(ticks),
        "reached": reached,
        "stop_reason": stop_reason,
        "target_rate_hz": rate_hz,
        "achieved_rate_hz": len(ticks) / duration if duration > 0 else float("nan"),
        "overruns": int((lat["tick"] > 1e3 / rate_hz).sum()),
        "latency_ms": {
            s: {"mean": float(v.mean()), "p50": float(np.median(v)), "p95": float(np.percentile(v, 95))}
            for s, v in lat.items()
        },
        "final_position_error_m": ticks[-1]["position_error_m"],
        "final_orientation_error_deg": ticks[-1]["orientation_error_deg"],
        "guard": None if verdicts[0] is None else {v: verdicts.count(v) for v in sorted(set(verdicts))},
    }


def format_summary(summary: dict) -> str:
    rows = [f"{'stage':<8} {'mean ms':>8} {'p50 ms':>8} {'p95 ms':>8}"]
    for stage, v in summary.get("latency_ms", {}).items():
        rows.append(f"{stage:<8} {v['mean']:>8.1f} {v['p50']:>8.1f} {v['p95']:>8.1f}")
    rows.append(
        f"{summary['ticks']} ticks, {summary.get('achieved_rate_hz', 0):.1f} Hz achieved of "
        f"{summary.get('target_rate_hz', 0):.0f} Hz, {summary.get('overruns', 0)} overruns; stopped: "
        f"{summary['stop_reason']}; final position error {summary.get('final_position_error_m', float('nan')) * 100:.1f} cm"
    )
    if summary.get("guard"):
        rows.append("guard: " + ", ".join(f"{n} {v}" for v, n in summary["guard"].items()) + " ticks")
    return "\n".join(rows)


def run(cfg: ReachConfig) -> dict:
    policy = PolicyStep(cfg.policy_path, cfg.device, cfg.guard, cfg.robot_margin)
    session = DryRunSession(cfg) if cfg.dry_run else ArmSession(cfg)
    ticks: list[dict] = []
    stop_reason = "crashed"
    close_error = None
    try:
        stop_reason = control_loop(session, policy, cfg.rate_hz, cfg.timeout_s, ticks, cfg.max_held_ticks)
    finally:
        try:
            session.close()
        except Exception as e:  # raised below, once the finished ticks are written
            close_error = e
            stop_reason += f"; closing the session failed: {e}"
        result = {
            "summary": summarize(ticks, cfg.rate_hz, stop_reason),
            "ticks": ticks,
            "target": session.target.tolist(),
            "goal": None if session.goal is None else np.asarray(session.goal).tolist(),
            "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items() if k != "robot"},
        }
        if cfg.log_file is not None:  # written on every exit, a crash included
            cfg.log_file.parent.mkdir(parents=True, exist_ok=True)
            cfg.log_file.write_text(json.dumps(result, indent=1, default=str))
    if close_error is not None:
        raise close_error
    return result


def main(argv: list[str] | None = None) -> dict:
    import lerobot_avoid_everything.real.cameras  # noqa: F401  (registers the replay depth camera type)
    from lerobot_avoid_everything._cli import parse_config

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = parse_config(ReachConfig, argv, "python -m lerobot_avoid_everything.real.reach")
    result = run(cfg)
    print(format_summary(result["summary"]))  # noqa: T201
    if cfg.log_file is not None:
        print(f"per-tick log: {cfg.log_file}")  # noqa: T201
    return result


if __name__ == "__main__":
    main()
