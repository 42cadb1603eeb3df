"""The goal configuration (`task.choose_goal`): each rule deterministic and admissible; the default is the one the
env hands the policy, from the primitives or from the camera's cloud."""

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.scenes import sample_scene_and_problems
from lerobot_avoid_everything.task import (
    GOAL_MARGIN_M,
    GOAL_PATH_STEP_RAD,
    NoAdmissibleGoalError,
    blocked_share,
    choose_goal,
    goal_candidates,
    observed_checker,
    pose_errors,
)


def _problems(family: str, seed: int, n: int = 4):
    scene, problems = sample_scene_and_problems(family, np.random.default_rng(seed), n)
    cub, cyl = scene.arrays()
    return cub, cyl, problems


def _rule_by_brute_force(target_pose, start, checker) -> np.ndarray:
    """The rule, spelled out one state at a time: among the admissible solutions, the one whose straight path from
    the start (states every 0.02 rad, the start excluded) has the smallest share of states the checker rejects,
    the nearest the start among equals."""
    candidates = goal_candidates(target_pose)
    clear = [g for g in candidates if checker.is_valid(g)]
    best = None
    for g in sorted(clear, key=lambda g: np.linalg.norm(g - start)):
        n = max(1, int(np.ceil(np.abs(g - start).max() / GOAL_PATH_STEP_RAD)))
        share = np.mean([not checker.is_valid(start + (g - start) * k / n) for k in range(1, n + 1)])
        if best is None or share < best[0]:
            best = (share, g)
    return best[1]


@pytest.mark.parametrize("family", ["tabletop", "cubby"])
def test_the_rule_picks_the_least_blocked_admissible_solution_and_always_the_same(family):
    cub, cyl, problems = _problems(family, 3)
    assert problems
    lo, hi = C.joint_range(C.PLANNING_RANGE_FRACTION)
    for p in problems:
        checker = observed_checker(cub, cyl)
        goal = choose_goal(p.target_pose, p.start, checker)
        # Same inputs, a fresh checker: the same goal, bit for bit.
        np.testing.assert_array_equal(
            goal, choose_goal(p.target_pose.copy(), p.start.copy(), observed_checker(cub, cyl))
        )
        # Reachable: it puts the gripper at the target; admissible: inside the planning range, clear of the scene
        # by the rule's margin, no self-collision.
        pos, ori = pose_errors(goal[None], p.target_pose)
        assert pos[0] < 1e-4 and ori[0] < 0.1
        assert ((goal >= lo) & (goal <= hi)).all()
        assert checker.is_valid(goal) and checker.margin == GOAL_MARGIN_M
        np.testing.assert_allclose(goal, _rule_by_brute_force(p.target_pose, p.start, checker), atol=1e-12)


def test_a_less_blocked_path_wins_over_a_nearer_more_blocked_one():
    """In cubbies the nearest solution is often behind a board seen from the start: the rule takes a farther one
    whose straight path from the start crosses less of the scene, and the nearest where they tie."""
    farther = problems_seen = 0
    for seed in range(6):
        cub, cyl, problems = _problems("cubby", seed)
        checker = observed_checker(cub, cyl)
        for p in problems:
            clear = goal_candidates(p.target_pose)
            clear = clear[checker.valid_batch(clear)]
            nearest = clear[np.argmin(np.linalg.norm(clear - p.start, axis=1))]
            goal = choose_goal(p.target_pose, p.start, checker)
            share = blocked_share(checker, p.start, np.stack([goal, nearest]))
            problems_seen += 1
            if share[0] == share[1]:
                np.testing.assert_array_equal(goal, nearest)
            else:
                assert share[0] < share[1]
                assert np.linalg.norm(goal - p.start) > np.linalg.norm(nearest - p.start)
                farther += 1
    assert farther >= problems_seen / 2, "the seeded cubby problems should mostly have nearest goals behind a board"


@pytest.mark.parametrize("family", ["tabletop", "cubby"])
def test_the_nearest_rule_picks_the_nearest_admissible_solution_and_always_the_same(family):
    """`rule="nearest"` (what data for imitation may plan to): the admissible solution nearest the start in joint
    space, whatever its path crosses; in cubbies it is often not the default rule's."""
    cub, cyl, problems = _problems(family, 3)
    differs = 0
    for p in problems:
        checker = observed_checker(cub, cyl)
        goal = choose_goal(p.target_pose, p.start, checker, rule="nearest")
        np.testing.assert_array_equal(
            goal, choose_goal(p.target_pose.copy(), p.start.copy(), observed_checker(cub, cyl), rule="nearest")
        )
        clear = [g for g in goal_candidates(p.target_pose) if checker.is_valid(g)]
        np.testing.assert_array_equal(goal, min(clear, key=lambda g: np.linalg.norm(g - p.start)))
        pos, ori = pose_errors(goal[None], p.target_pose)
        assert pos[0] < 1e-4 and ori[0] < 0.1 and checker.is_valid(goal)
        differs += not np.array_equal(goal, choose_goal(p.target_pose, p.start, checker))
    if family == "cubby":
        assert differs, "in these cubby problems some nearest goal should lie behind a board"
    with pytest.raises(ValueError, match="goal `rule` must be one of .*'roomy'"):
        choose_goal(problems[0].target_pose, problems[0].start, observed_checker(cub, cyl), rule="roomy")


def test_the_start_decides_between_solutions():
    """Two starts near two different IK solutions of one target get those solutions: the goal is the start's."""
    cub, cyl, problems = _problems("tabletop", 5)
    p = problems[0]
    checker = observed_checker(cub, cyl)
    candidates = goal_candidates(p.target_pose)
    clear = candidates[checker.valid_batch(candidates)]
    a, b = clear[0], clear[np.argmax(np.linalg.norm(clear - clear[0], axis=1))]
    assert np.linalg.norm(a - b) > 0.5
    np.testing.assert_array_equal(choose_goal(p.target_pose, a + 0.01, checker), a)
    np.testing.assert_array_equal(choose_goal(p.target_pose, b + 0.01, checker), b)


def test_a_target_without_an_admissible_solution_is_named():
    cub, cyl, problems = _problems("tabletop", 3)
    far = np.array([3.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0])
    with pytest.raises(NoAdmissibleGoalError, match=r"target pose \[3\.0, 0\.0, 0\.5.*out of reach"):
        choose_goal(far, C.NEUTRAL_CONFIG, observed_checker(cub, cyl))
    # A box swallowing the target: every solution collides.
    target = problems[0].target_pose
    box = np.array([[*target[:3], 1, 0, 0, 0, 0.3, 0.3, 0.3]])
    with pytest.raises(NoAdmissibleGoalError, match="all .* IK solutions collide"):
        choose_goal(target, C.NEUTRAL_CONFIG, observed_checker(box, np.zeros((0, 9))))
    with pytest.raises(ValueError, match="target_pose"):
        choose_goal(target[:6], C.NEUTRAL_CONFIG, observed_checker(cub, cyl))


def test_the_cloud_checker_sees_only_the_cloud():
    """From a cloud, a goal is refused only where the cloud has points: an obstacle the camera did not see does
    not count (the rule never reads the true scene behind a depth camera)."""
    from lerobot_avoid_everything.geometry.sampling import sample_scene_surface

    cub, cyl, problems = _problems("cubby", 2)
    p = problems[0]
    g = torch.Generator().manual_seed(0)
    cloud = sample_scene_surface(torch.as_tensor(cub)[None], torch.as_tensor(cyl)[None], 20_000, g)[0].numpy()
    from_cloud = choose_goal(p.target_pose, p.start, observed_checker(cloud=cloud))
    assert observed_checker(cloud=cloud).is_valid(from_cloud)
    empty = observed_checker(cloud=np.zeros((0, 3)))
    candidates = goal_candidates(p.target_pose)
    free = candidates[empty.valid_batch(candidates)]  # self-collision only
    assert len(free)
    np.testing.assert_allclose(
        choose_goal(p.target_pose, p.start, empty), _rule_by_brute_force(p.target_pose, p.start, empty), atol=1e-12
    )


def test_the_env_hands_the_policy_the_rules_goal_once_per_episode():
    from lerobot_avoid_everything.contract import ENV_GOAL
    from lerobot_avoid_everything.sim.env import AvoidEverythingEnv, EpisodeProblem, sample_problem

    problem = sample_problem("tabletop", np.random.default_rng(11))
    env = AvoidEverythingEnv(task="tabletop")
    obs, _ = env.reset(options={"problem": problem})
    expected = choose_goal(problem.target, problem.start, observed_checker(problem.cuboids, problem.cylinders))
    np.testing.assert_allclose(obs[ENV_GOAL], expected.astype(np.float32))
    obs, *_ = env.step(np.asarray(problem.start) + 0.05)
    np.testing.assert_allclose(obs[ENV_GOAL], expected.astype(np.float32))  # not re-chosen from the new state
    # A goal the caller already has is used as given.
    mine = EpisodeProblem(**{**problem.__dict__, "goal": np.asarray(C.NEUTRAL_CONFIG)})
    obs, _ = env.reset(options={"problem": mine})
    np.testing.assert_allclose(obs[ENV_GOAL], np.asarray(C.NEUTRAL_CONFIG, dtype=np.float32))
    env.close()


def test_from_the_depth_camera_the_env_chooses_from_the_cloud():
    from lerobot_avoid_everything.sim.env import AvoidEverythingEnv, sample_problem

    problem = sample_problem("cubby", np.random.default_rng(4))
    env = AvoidEverythingEnv(task="cubby", obs_type="depth")
    env.reset(seed=0, options={"problem": problem})
    try:
        expected = choose_goal(problem.target, problem.start, observed_checker(cloud=env.cloud()))
        np.testing.assert_array_equal(env.goal, expected)
        assert observed_checker(cloud=env.cloud()).is_valid(env.goal)
    finally:
        env.close()
