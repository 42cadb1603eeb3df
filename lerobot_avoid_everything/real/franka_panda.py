"""`FrankaPanda`: the Panda as a LeRobot `Robot`, through franky-control (the Franka network protocol).

Observation: `panda_joint{i}.pos` (rad) and, per configured camera, its newest depth frame `(H, W, 1)` in device
units under the camera's name. Action: `panda_joint{i}.pos`, the next absolute joint target (what the
Mπformer outputs). Every action passes `real.safety` before it reaches the arm: refused (arm held, error) when
it is not finite or outside the joint limits, or when the newest depth frame or the observation behind the
action is older than `max_input_age_s`; otherwise limited per tick by the velocity and acceleration limits. The
target actually sent is returned. Targets stream as preempting franky joint motions, so the arm follows the
newest one with franky's own jerk-limited trajectory generation on top.
"""

from __future__ import annotations

import logging
import time
from functools import cached_property

import numpy as np
from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot

from lerobot_avoid_everything.real.config_franka_panda import JOINT_KEYS, FrankaPandaConfig
from lerobot_avoid_everything.real.safety import (
    StaleInputError,
    StepLimiter,
    StepLimits,
    UnsafeCommandError,
    check_target,
    is_real_number,
)

logger = logging.getLogger(__name__)


def _joint_vector(action: dict) -> np.ndarray:
    """The action's joint targets in `JOINT_KEYS` order; `UnsafeCommandError` naming a missing or non-numeric one."""
    missing = [k for k in JOINT_KEYS if k not in action]
    if missing:
        raise UnsafeCommandError(f"action lacks {missing}; expected keys {list(JOINT_KEYS)}")
    q = np.empty(len(JOINT_KEYS))
    for i, k in enumerate(JOINT_KEYS):
        if not is_real_number(action[k]):  # float() would take "0.5", True and numpy complex numbers
            raise UnsafeCommandError(f"action[{k!r}] is not a real number: {action[k]!r}")
        q[i] = float(np.asarray(action[k]).reshape(-1)[0])
    return q


class FrankaPanda(Robot):
    config_class = FrankaPandaConfig
    name = "franka_panda"

    def __init__(self, config: FrankaPandaConfig):
        super().__init__(config)
        self.config = config
        self.cameras = make_cameras_from_configs(config.cameras)
        self.limits = StepLimits(dt=1.0 / config.control_rate_hz, speed_fraction=config.dynamics_factor)
        self._arm = None
        self._limiter: StepLimiter | None = None
        self._obs_time: float | None = None
        self._frame_times: dict[str, float] = {}

    # --- features -------------------------------------------------------------------------------------------
    @cached_property
    def observation_features(self) -> dict:
        cams = {n: (c.height, c.width, 1) for n, c in self.config.cameras.items()}
        return {**dict.fromkeys(JOINT_KEYS, float), **cams}

    @cached_property
    def action_features(self) -> dict:
        return dict.fromkeys(JOINT_KEYS, float)

    @property
    def is_connected(self) -> bool:
        return self._arm is not None and all(c.is_connected for c in self.cameras.values())

    @property
    def is_calibrated(self) -> bool:
        return True  # joint encoders are absolute; camera calibration lives in `calibration_file`

    def calibrate(self) -> None:
        pass

    # --- lifecycle ------------------------------------------------------------------------------------------
    def connect(self, calibrate: bool = True) -> None:
        import franky

        if self._arm is not None:
            raise RuntimeError(f"{self} is already connected")
        realtime = franky.RealtimeConfig.Enforce if self.config.realtime else franky.RealtimeConfig.Ignore
        try:
            self._arm = franky.Robot(self.config.fci_ip, realtime_config=realtime)
        except Exception as e:
            raise ConnectionError(f"cannot connect to the arm at fci_ip={self.config.fci_ip!r}: {e}") from e
        self._arm.recover_from_errors()
        for cam in self.cameras.values():
            cam.connect()
        self.configure()
        self._limiter = StepLimiter(self.limits)  # refuses every command until a good reading
        self._limiter.reset(self.joint_positions())  # a bad one: a named error
        logger.info("%s connected at %s, q=%s", self, self.config.fci_ip, np.round(self._limiter.q_cmd, 3))

    def configure(self) -> None:
        self._arm.relative_dynamics_factor = self.config.dynamics_factor

    def disconnect(self) -> None:
        if self._arm is not None:
            try:
                self.hold()
                self._arm.join_motion(timeout=2.0)
            finally:
                self._arm = None
        for cam in self.cameras.values():
            if cam.is_connected:
                cam.disconnect()

    # --- I/O ------------------------------------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        self._require_connected()
        return np.asarray(self._arm.current_joint_state.position, dtype=np.float64)

    def get_observation(self) -> dict:
        self._require_connected()
        obs = dict(zip(JOINT_KEYS, self.joint_positions().tolist(), strict=True))
        for name, cam in self.cameras.items():
            # Peek without waiting: the newest frame and when it was captured; the watchdog judges its age.
            obs[name] = cam.read_latest_depth(max_age_ms=10**9)
            self._frame_times[name] = cam.latest_timestamp
        self._obs_time = time.perf_counter()
        return obs

    def send_action(self, action: dict) -> dict:
        import franky

        self._require_connected()
        try:
            q_target = _joint_vector(action)
            self._watchdog()
            q_send = self._limiter(q_target)
        except (UnsafeCommandError, StaleInputError):
            self.hold()
            raise
        self._arm.move(franky.JointMotion(q_send.tolist(), return_when_finished=False), asynchronous=True)
        return dict(zip(JOINT_KEYS, q_send.tolist(), strict=True))

    def preview_action(self, action: dict) -> dict:
        """The joint targets `send_action(action)` would send now (the same checks and step limits), with nothing
        sent and the limiter unchanged; refused inputs raise as in `send_action`, without holding the arm."""
        self._require_connected()
        q_send = self._limiter.preview(_joint_vector(action))
        return dict(zip(JOINT_KEYS, q_send.tolist(), strict=True))

    def hold(self) -> None:
        """Stop where the arm is (franky decelerates within its dynamics limits) and restart the step limits from
        the joint reading; a bad reading raises `UnsafeCommandError` and commands stay refused."""
        import franky

        self._arm.move(franky.JointStopMotion(), asynchronous=True)
        try:
            self._limiter.reset(self.joint_positions())
        except UnsafeCommandError as e:
            logger.error("arm held with a bad joint reading: %s", e)
            raise

    def move_to(self, q: np.ndarray, timeout_s: float = 30.0) -> None:
        """Blocking point-to-point joint motion (franky's trajectory, dynamics factor applied), e.g. to home."""
        import franky

        q = check_target(q)
        self._arm.move(franky.JointMotion(q.tolist()), asynchronous=True)
        if not self._arm.join_motion(timeout=timeout_s):
            self.hold()
            raise TimeoutError(f"move_to did not finish within {timeout_s} s")
        self._limiter.reset(self.joint_positions())

    def _watchdog(self) -> None:
        now, bound = time.perf_counter(), self.config.max_input_age_s
        if self._obs_time is None:
            raise StaleInputError("send_action before any get_observation: the action is based on nothing")
        if now - self._obs_time > bound:
            raise StaleInputError(
                f"the observation behind this action is {now - self._obs_time:.3f} s old (bound {bound} s)"
            )
        for name, stamp in self._frame_times.items():
            if stamp is None or now - stamp > bound:
                age = "never" if stamp is None else f"{now - stamp:.3f} s old"
                raise StaleInputError(f"newest depth frame of camera {name!r} is {age} (bound {bound} s)")

    def _require_connected(self) -> None:
        if self._arm is None:
            from lerobot.utils.errors import DeviceNotConnectedError

            raise DeviceNotConnectedError(f"{self} is not connected")
