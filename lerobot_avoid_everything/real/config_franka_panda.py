"""`FrankaPandaConfig`, registered with LeRobot's `RobotConfig` as `franka_panda` (light: imports only LeRobot's
config classes, so the discovery shim can import it and `--robot.type=franka_panda` works in every LeRobot CLI).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lerobot.cameras.configs import CameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_avoid_everything.robot.constants import JOINT_NAMES

# The robot's observation and action keys for the joints (rad), LeRobot's `<motor>.pos` convention.
JOINT_KEYS = tuple(f"{name}.pos" for name in JOINT_NAMES)

# The usual Panda home pose (franka-sim's own start pose lines joints 1 and 3 up).
HOME_Q = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)


@RobotConfig.register_subclass("franka_panda")
@dataclass
class FrankaPandaConfig(RobotConfig):
    # --- connection (franky-control, the Franka network protocol) ---
    fci_ip: str = "172.16.0.2"
    # Real-time scheduling of libfranka's control thread. Off only for simulators and non-RT kernels.
    realtime: bool = True
    # The fraction of the Panda's velocity, acceleration and jerk limits the arm moves at: franky's scaling of
    # every motion it generates, and the safety layer's per-tick bound on each command. One number for both: a
    # command bound above franky's lets the commands run ahead of the arm, away from the motion the run-time guard
    # judged from the joint reading. Before the reach loop judged what the limiter sends, a guarded reach then
    # entered the box it was shown; since, such a bound gets the arm stopped on 9-25 of 40 ticks instead of 1-3
    # (tests/real/test_franka.py's guarded reach).
    dynamics_factor: float = 0.2

    # --- depth cameras (LeRobot camera configs, e.g. intelrealsense with use_depth=true) ---
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    # JSON {camera name: intrinsics, depth_scale, T_base_camera} (see real.cloud.save_calibrations).
    calibration_file: Path | None = None

    # --- safety (real.safety): applied to every send_action, never bypassed ---
    control_rate_hz: float = 25.0  # the tick the per-step limits are derived for
    max_input_age_s: float = 0.2  # watchdog: newest depth frame and the observation behind an action
    home_q: tuple[float, ...] = HOME_Q

    def __post_init__(self):
        super().__post_init__()
        # Bounds that keep the safety layer on: a near-zero rate makes the per-tick step unbounded, an infinite
        # input age switches the watchdog off.
        if not 1.0 <= self.control_rate_hz <= 1000.0:
            raise ValueError(f"control_rate_hz must be in [1, 1000] Hz, got {self.control_rate_hz}")
        if not 0 < self.dynamics_factor <= 1:
            raise ValueError(f"dynamics_factor must be in (0, 1], got {self.dynamics_factor}")
        if not 0 < self.max_input_age_s <= 1.0:
            raise ValueError(f"max_input_age_s must be in (0, 1] s, got {self.max_input_age_s}")
        if len(self.home_q) != 7:
            raise ValueError(f"home_q needs 7 joint angles, got {len(self.home_q)}")
        if self.cameras and self.calibration_file is None:
            raise ValueError(f"cameras {sorted(self.cameras)} need a calibration_file (intrinsics and extrinsics)")
