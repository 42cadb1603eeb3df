"""The project's keys of the data contract (shared/DESIGN.md), spelled once.

LeRobot's own keys (`observation.state`, `observation.environment_state`, `action`) come from
`lerobot.utils.constants`; this module owns the rest, and the env-side names that LeRobot's
`preprocess_observation` maps onto them. Plain strings and sizes: every layer may import it.
"""

OBS_TARGET = "observation.target"  # (7,) target `right_gripper` pose, base frame: xyz + quaternion wxyz
# (7,) rad: the goal configuration, the one IK solution of the target that `task.choose_goal` chose for the problem
OBS_GOAL = "observation.goal"
OBS_SCENE_CUBOIDS = "observation.scene.cuboids"  # (MAX_CUBOIDS, 10): centre, wxyz, full sizes; zero rows pad
OBS_SCENE_CYLINDERS = "observation.scene.cylinders"  # (MAX_CYLINDERS, 9): centre, wxyz, radius, height

MAX_CUBOIDS, MAX_CYLINDERS = 40, 16  # padded rows of the scene arrays (datasets, env, checkpoints)

# The gym env's observation names and the contract keys LeRobot's `preprocess_observation` gives them.
ENV_STATE, ENV_TARGET, ENV_GOAL = "agent_pos", "target", "goal"
ENV_SCENE_CUBOIDS, ENV_SCENE_CYLINDERS = "scene.cuboids", "scene.cylinders"
ENV_CLOUD = "environment_state"  # → LeRobot's `observation.environment_state`
ENV_TO_CONTRACT = {
    ENV_TARGET: OBS_TARGET,
    ENV_GOAL: OBS_GOAL,
    ENV_SCENE_CUBOIDS: OBS_SCENE_CUBOIDS,
    ENV_SCENE_CYLINDERS: OBS_SCENE_CYLINDERS,
}
