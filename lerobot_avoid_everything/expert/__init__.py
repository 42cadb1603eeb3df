"""The planning expert: OMPL planning, shortcutting, smoothing and time parameterisation (appendix B)."""

from lerobot_avoid_everything.expert.planner import PLANNERS, ExpertConfig, ExpertResult, plan_path, solve
from lerobot_avoid_everything.expert.trajectory import path_length, shortcut, time_parameterize

__all__ = [
    "PLANNERS",
    "ExpertConfig",
    "ExpertResult",
    "path_length",
    "plan_path",
    "shortcut",
    "solve",
    "time_parameterize",
]
