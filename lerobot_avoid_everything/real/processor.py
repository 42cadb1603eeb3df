"""The robot-side processor step that turns `FrankaPanda`'s raw observation into the policy's inputs.

Registered with LeRobot's `ProcessorStepRegistry` as `avoid_everything_depth_to_cloud`, so it can sit in any
`RobotProcessorPipeline` (e.g. the `robot_observation_processor` of LeRobot's rollout engine) and be saved and
reloaded by name. In: `panda_joint{i}.pos` and one depth frame per calibrated camera (under the camera's name).
Out: `observation.state (7,)` and `observation.environment_state (num_points, 3)`, the obstacle cloud in the
base frame with the robot removed (`real.cloud.CloudBuilder`); the depth frames are consumed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from lerobot.configs import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.processor.pipeline import ObservationProcessorStep, ProcessorStepRegistry
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

from lerobot_avoid_everything.real.cloud import CloudBuilder, load_calibrations
from lerobot_avoid_everything.real.config_franka_panda import JOINT_KEYS
from lerobot_avoid_everything.robot import constants as C


@ProcessorStepRegistry.register("avoid_everything_depth_to_cloud")
@dataclass
class DepthToCloudProcessorStep(ObservationProcessorStep):
    calibration_file: str = ""
    num_points: int = 4096
    workspace_min: tuple[float, float, float] = (-1.0, -1.0, -0.05)
    workspace_max: tuple[float, float, float] = (1.5, 1.0, 1.5)
    robot_margin: float = 0.03
    pixel_stride: int = 2
    seed: int = 0

    def __post_init__(self):
        if not self.calibration_file:
            raise ValueError("DepthToCloudProcessorStep needs `calibration_file` (see real.cloud.save_calibrations)")
        self.builder = CloudBuilder(
            load_calibrations(self.calibration_file),
            num_points=self.num_points,
            workspace_min=tuple(self.workspace_min),
            workspace_max=tuple(self.workspace_max),
            robot_margin=self.robot_margin,
            pixel_stride=self.pixel_stride,
            seed=self.seed,
        )

    def observation(self, observation: dict) -> dict:
        missing = [k for k in JOINT_KEYS if k not in observation]
        if missing:
            raise KeyError(f"observation lacks joint positions {missing}")
        q = np.array([float(observation[k]) for k in JOINT_KEYS])
        frames = {name: observation.pop(name) for name in self.builder.calibrations if name in observation}
        observation[OBS_STATE] = q.astype(np.float32)
        observation[OBS_ENV_STATE] = self.builder(frames, q)
        return observation

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        obs = {
            k: v
            for k, v in features.get(PipelineFeatureType.OBSERVATION, {}).items()
            if k not in self.builder.calibrations
        }
        obs[OBS_STATE] = PolicyFeature(type=FeatureType.STATE, shape=(C.DOF,))
        obs[OBS_ENV_STATE] = PolicyFeature(type=FeatureType.ENV, shape=(self.num_points, 3))
        return {**features, PipelineFeatureType.OBSERVATION: obs}

    def get_config(self) -> dict:
        return {
            "calibration_file": self.calibration_file,
            "num_points": self.num_points,
            "workspace_min": list(self.workspace_min),
            "workspace_max": list(self.workspace_max),
            "robot_margin": self.robot_margin,
            "pixel_stride": self.pixel_stride,
            "seed": self.seed,
        }
