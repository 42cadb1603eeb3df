"""The LeRobot `EnvConfig` of the simulated reaching task, registered as `avoid_everything`.

`lerobot-eval --policy.path=... --env.type=avoid_everything --env.task=cubby [--env.obs_type=depth]` builds
`AvoidEverything/<task>-v0` (sim/env.py) through LeRobot's own `make_env`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_avoid_everything.contract import (
    ENV_CLOUD,
    ENV_GOAL,
    ENV_SCENE_CUBOIDS,
    ENV_SCENE_CYLINDERS,
    ENV_STATE,
    ENV_TARGET,
    ENV_TO_CONTRACT,
    MAX_CUBOIDS,
    MAX_CYLINDERS,
)
from lerobot_avoid_everything.geometry.camera import DEPTH_CLOUD_POINTS
from lerobot_avoid_everything.geometry.scene import CUBOID_DIM, CYLINDER_DIM
from lerobot_avoid_everything.task import DEFAULT_FPS, EPISODE_LENGTH


@EnvConfig.register_subclass("avoid_everything")
@dataclass
class AvoidEverythingEnvConfig(EnvConfig):
    task: str | None = "cubby"
    fps: int = DEFAULT_FPS
    episode_length: int = EPISODE_LENGTH
    obs_type: str = "scene"  # "scene": the true primitives; "depth": a randomised depth camera's cloud
    num_cloud_points: int = DEPTH_CLOUD_POINTS
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(7,)),
            ENV_STATE: PolicyFeature(type=FeatureType.STATE, shape=(7,)),
            ENV_TARGET: PolicyFeature(type=FeatureType.STATE, shape=(7,)),
            ENV_GOAL: PolicyFeature(type=FeatureType.STATE, shape=(7,)),
        }
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            ENV_STATE: OBS_STATE,
            ENV_CLOUD: OBS_ENV_STATE,
            **ENV_TO_CONTRACT,
        }
    )

    def __post_init__(self):
        from lerobot_avoid_everything.scenes.families import FAMILIES

        if self.task not in FAMILIES:
            raise ValueError(f"`env.task` must be one of {sorted(FAMILIES)}, got {self.task!r}")
        if self.obs_type == "scene":
            self.features[ENV_SCENE_CUBOIDS] = PolicyFeature(type=FeatureType.STATE, shape=(MAX_CUBOIDS, CUBOID_DIM))
            self.features[ENV_SCENE_CYLINDERS] = PolicyFeature(
                type=FeatureType.STATE, shape=(MAX_CYLINDERS, CYLINDER_DIM)
            )
        elif self.obs_type == "depth":
            self.features[ENV_CLOUD] = PolicyFeature(type=FeatureType.ENV, shape=(self.num_cloud_points, 3))
        else:
            raise ValueError(f"`env.obs_type` must be 'scene' or 'depth', got {self.obs_type!r}")

    @property
    def package_name(self) -> str:
        return "lerobot_avoid_everything.sim"

    @property
    def gym_id(self) -> str:
        return f"AvoidEverything/{self.task}-v0"

    @property
    def gym_kwargs(self) -> dict:
        return {
            "obs_type": self.obs_type,
            "episode_length": self.episode_length,
            "fps": self.fps,
            "num_cloud_points": self.num_cloud_points,
            "render_mode": self.render_mode,
        }
