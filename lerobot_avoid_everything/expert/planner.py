"""The planning expert: OMPL in joint space, then shortcutting and a time-parameterised spline.

Appendix B of the paper: an asymptotically optimal planner with a path-length objective (the paper used AIT*,
which the PyPI build of OMPL lacks; AORRTC and BIT* are here, RRTConnect for speed), every state within the
margin (5 mm) of an obstacle or in self-collision invalid, joint ranges shrunk to 95 %, then shortcutting and
a smooth spline timed near-optimally within the velocity and acceleration limits (phase-plane passes),
resampled at the dataset's timestep, at most 60 steps, every waypoint and every segment between waypoints
re-checked. Failures come back with a reason.

Default: 0.1 s of BIT* rather than the paper's 20 s of AIT*. BIT* is asymptotically optimal with the
path-length objective, but after shortcutting, longer planning barely shortens the paths (benchmarks/RESULTS.md:
within a few per cent of 20 s BIT* on the same problems) while the expert's time per problem, the cost of the
whole dataset, scales with the limit. AORRTC is
selectable, but OMPL 2.0.1's Python build returns a broken path from it with several goal states; such paths
are caught and reported as failures.
"""

from __future__ import annotations

import functools
import time
from dataclasses import asdict, dataclass

import numpy as np

from lerobot_avoid_everything.expert.trajectory import TIMINGS, shortcut, time_parameterize
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.task import DEFAULT_FPS

PLANNERS = ("aorrtc", "bitstar", "rrtconnect")


@dataclass
class ExpertConfig:
    planner: str = "bitstar"
    # The planning budget: validity checks per problem, so that a seed gives the same plan on any machine under
    # any load (10,000 solve about as many cubby problems as 0.1 s did); the time limit is a safety cap, and
    # results say when it ended the planning (`ExpertResult.time_capped`). None: the time limit alone decides.
    check_budget: int | None = 10_000
    time_limit: float = 1.0  # s per problem
    margin: float = 0.005  # m; the conservative DAgger expert uses 0.02
    # Shortcuts keep this much (m) beyond the margin, so the spline through them has room: with the tight scene
    # set, shortcuts graze the margin and the spline's millimetre deviations failed 8 of 32 cubby problems
    # without it, 0 of 32 with 2 mm (8 scenes, seeds 0..7). The path stays valid at `margin`.
    smoothing_clearance: float = 0.002
    # A start inside the margin but in no contact (DAgger's states before a collision) is first moved out of it
    # along the clearance's gradient (`expert.escape`), then planned from; goals all inside the margin (targets
    # near walls, for the 2 cm expert) are reached by the same way out, reversed. False refuses both
    # (start_in_collision; no goal survives the margin).
    escape_start: bool = True
    joint_range_fraction: float = C.PLANNING_RANGE_FRACTION
    edge_resolution: float = 0.01  # rad (max over joints) between checked states along an edge
    shortcut_iterations: int = 300
    fps: int = DEFAULT_FPS  # dataset frames per second
    max_steps: int = 60
    # Which ends of a trajectory are at rest (`trajectory.TIMINGS`). "cruise_stop" by the figures of
    # benchmarks/RESULTS.md ("timing"): a first step well above the policy's input noise (no creeping start,
    # unlike "rest") and the solve rate of "rest" in tight cubbies (a goal reached at speed overshoots it).
    timing: str = "cruise_stop"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.timing not in TIMINGS:
            raise ValueError(f"`timing` must be one of {sorted(TIMINGS)}, got {self.timing!r}")
        if self.planner not in PLANNERS:
            raise ValueError(f"`planner` must be one of {PLANNERS}, got {self.planner!r}")
        if self.check_budget is not None and self.check_budget < 1:
            raise ValueError(f"`check_budget` must be >= 1 (or None), got {self.check_budget}")
        for name in ("time_limit", "edge_resolution"):
            if not getattr(self, name) > 0:
                raise ValueError(f"`{name}` must be positive, got {getattr(self, name)}")
        if not 0 <= self.margin < 0.2:
            raise ValueError(f"`margin` must be in [0, 0.2) m, got {self.margin}")
        if not 0 <= self.smoothing_clearance < 0.05:
            raise ValueError(f"`smoothing_clearance` must be in [0, 0.05) m, got {self.smoothing_clearance}")
        if not 0 < self.joint_range_fraction <= 1:
            raise ValueError(f"`joint_range_fraction` must be in (0, 1], got {self.joint_range_fraction}")
        if self.fps < 1 or self.max_steps < 2:
            raise ValueError(f"`fps` >= 1 and `max_steps` >= 2 required, got {self.fps}, {self.max_steps}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class ExpertResult:
    success: bool
    reason: str  # "ok" or why it failed
    trajectory: np.ndarray | None  # (T, 7) at 1/fps, start to goal
    planning_time: float
    smoothing_time: float
    # The time limit ended the planning before the check budget did: this plan depends on the machine's speed.
    time_capped: bool = False
    # The start lay inside the margin and the trajectory first leaves it (`expert.escape`).
    escaped: bool = False
    # Every goal lay inside the margin and the trajectory ends by entering it (the escape from the goal, reversed).
    approached: bool = False


def _plannable(checker, start: np.ndarray, goals: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """The goals inside the planning range and the reason the problem cannot be planned (None if it can)."""
    if not ((start >= lo) & (start <= hi)).all():
        return goals, "start_outside_joint_range"
    goals = goals[((goals >= lo) & (goals <= hi)).all(axis=1)]
    if len(goals) == 0:
        return goals, "goal_outside_joint_range"
    if not checker.is_valid(start):
        return goals, "start_in_collision"
    return goals, None


def _state(space, q: np.ndarray):
    state = space.allocState()
    for i in range(C.DOF):
        state[i] = float(q[i])
    return state


def _path_array(path) -> np.ndarray:
    # Copy each state as soon as it is read: the bindings hand out views that later reads may reuse.
    out = np.empty((path.getStateCount(), C.DOF))
    for k in range(len(out)):
        st = path.getState(k)
        out[k] = [st[i] for i in range(C.DOF)]
    return out


def _termination(cfg: ExpertConfig, checks: list[int]):
    """Stop after `cfg.check_budget` validity checks (the same plan for the same seed, whatever the machine's
    load), or at `cfg.time_limit` seconds, the safety cap (or the only budget when `check_budget` is None)."""
    import ompl.base as ob

    cap = ob.timedPlannerTerminationCondition(cfg.time_limit)
    if cfg.check_budget is None:
        return cap
    budget = int(cfg.check_budget)
    return ob.plannerOrTerminationCondition(ob.PlannerTerminationCondition(lambda: checks[0] >= budget), cap)


@functools.cache
def _edge_validator_class():
    """The validator's class, built on first use: OMPL is imported only when planning."""
    import ompl.base as ob

    class EdgeValidator(ob.MotionValidator):
        """OMPL's discrete motion validator in one call per edge (`checker.edge_checks`): the same states in
        the same order, counted in `checks`, so plans and the check budget are those of per-state callbacks,
        without a Python call per state."""

        def __init__(self, si, space, checker, checks: list[int]):
            super().__init__(si)
            self._space, self._checker, self._checks = space, checker, checks
            self._q0, self._q1 = np.empty(C.DOF), np.empty(C.DOF)

        def checkMotion(self, s1, s2, *last_valid) -> bool:  # noqa: N802 (OMPL's name)
            if last_valid:
                raise NotImplementedError("checkMotion with a last valid state is not used by the planners here")
            for i in range(C.DOF):
                self._q0[i] = s1[i]
                self._q1[i] = s2[i]
            ok, n = self._checker.edge_checks(self._q0, self._q1, self._space.validSegmentCount(s1, s2))
            self._checks[0] += n
            return ok

    return EdgeValidator


def plan_path(checker, start: np.ndarray, goals: np.ndarray, cfg: ExpertConfig) -> tuple[np.ndarray | None, str, bool]:
    """An OMPL path `(N, 7)` from `start` to any of `goals` (or None), the reason, and whether the time limit
    rather than the check budget ended the planning."""
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou

    if hasattr(ou, "LogLevel"):
        ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(int(cfg.seed) % (2**31 - 1) + 1)
    lo, hi = C.joint_range(cfg.joint_range_fraction)
    goals, reason = _plannable(checker, start, goals, lo, hi)
    if reason:
        return None, reason, False
    space = ob.RealVectorStateSpace(C.DOF)
    bounds = ob.RealVectorBounds(C.DOF)
    for i in range(C.DOF):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    buf = np.empty(C.DOF)

    checks = [0]

    def valid(state) -> bool:
        checks[0] += 1
        for i in range(C.DOF):
            buf[i] = state[i]
        return checker.is_valid(buf)

    si.setStateValidityChecker(valid)
    # OMPL's resolution is a fraction of the space's extent; convert from rad per joint (conservatively).
    si.setStateValidityCheckingResolution(cfg.edge_resolution / space.getMaximumExtent())
    if hasattr(checker, "edge_checks"):
        # Compiled on first use (or loaded from numba's cache) here, not inside the time-capped planning, where
        # the compile would end the first plan of a process early and make it differ from a rerun.
        checker.edge_checks(np.asarray(start, dtype=np.float64), np.asarray(start, dtype=np.float64), 1)
        si.setMotionValidator(_edge_validator_class()(si, space, checker, checks))
    si.setup()
    pdef = ob.ProblemDefinition(si)
    pdef.addStartState(_state(space, start))
    goal = ob.GoalStates(si)
    for g in goals:
        goal.addState(_state(space, g))
    pdef.setGoal(goal)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    planner = {"aorrtc": og.AORRTC, "bitstar": og.BITstar, "rrtconnect": og.RRTConnect}[cfg.planner](si)
    planner.setProblemDefinition(pdef)
    planner.setup()
    t0 = time.perf_counter()
    status = planner.solve(_termination(cfg, checks))
    capped = cfg.check_budget is not None and checks[0] < cfg.check_budget
    capped = capped and time.perf_counter() - t0 >= cfg.time_limit
    if not pdef.hasExactSolution():
        status = status.asString() if hasattr(status, "asString") else status
        return None, f"no_plan ({status}{', time cap' if capped else ''})", capped
    out = _path_array(pdef.getSolutionPath())
    # Guard against planner bugs (AORRTC in OMPL 2.0.1's Python build returns [goal, goal] with GoalStates).
    if np.abs(out[0] - start).max() > 1e-6 or np.abs(goals - out[-1]).max(axis=1).min() > 1e-6:
        return None, "planner_returned_invalid_path", capped
    return out, "ok", capped


def solve(checker, start: np.ndarray, goals: np.ndarray, cfg: ExpertConfig, rng: np.random.Generator) -> ExpertResult:
    """Plan, shortcut and time-parameterise one problem. `checker`: `is_valid`, `valid_batch`, `motion_valid`,
    its `margin` (m) and `with_margin(m)` (the same checker at another margin), as `PlannerCollisionChecker`;
    with its `scene` rows too, a start inside the margin but in no contact is first moved out of the margin, and
    goals all inside it are reached from outside it (`cfg.escape_start`)."""
    t0 = time.perf_counter()
    start, goals = np.asarray(start, dtype=np.float64), np.asarray(goals, dtype=np.float64)
    (escape, start_floor), (approach, goal_floor), goals, reason = _ends(checker, start, goals, cfg, rng)
    if reason:
        return ExpertResult(False, reason, None, time.perf_counter() - t0, 0.0)
    path, reason, capped = plan_path(
        checker,
        start if escape is None else escape[-1],
        goals if approach is None else approach[:1],
        cfg,
    )
    t1 = time.perf_counter()
    if path is None:
        return ExpertResult(False, reason, None, t1 - t0, 0.0, capped)
    strict = checker.with_margin(checker.margin + cfg.smoothing_clearance) if cfg.smoothing_clearance else checker
    path = shortcut(path, strict, cfg.shortcut_iterations, cfg.edge_resolution, rng)
    if escape is not None:
        path = np.concatenate([escape[:-1], path])
    if approach is not None:
        path = np.concatenate([path, approach[1:]])
    valid = None
    if escape is not None or approach is not None:
        from lerobot_avoid_everything.expert.escape import trajectory_check

        valid = trajectory_check(checker, start_floor, goal_floor, cfg.edge_resolution)
    traj, reason = time_parameterize(
        path,
        1.0 / cfg.fps,
        C.VELOCITY_LIMITS,
        C.ACCELERATION_LIMITS,
        checker,
        cfg.max_steps,
        cfg.edge_resolution,
        timing=cfg.timing,
        valid=valid,
    )
    t2 = time.perf_counter()
    return ExpertResult(
        traj is not None, reason, traj, t1 - t0, t2 - t1, capped, escape is not None, approach is not None
    )


def _ends(checker, start: np.ndarray, goals: np.ndarray, cfg: ExpertConfig, rng: np.random.Generator):
    """The ends inside the margin: `((escape, start floor), (approach, goal floor), goals kept, reason)`; an
    escape or approach of None where that end keeps the margin; a reason where the problem cannot be planned."""
    escapes = cfg.escape_start and hasattr(checker, "scene")
    escape, start_floor = None, None
    if escapes and not checker.is_valid(start):
        escape, start_floor, reason = _leave_margin(checker, start, cfg, rng)
        if escape is None:
            return (None, None), (None, None), goals, reason
    clear = checker.valid_batch(goals) if len(goals) else np.zeros(0, dtype=bool)
    if clear.any() or len(goals) == 0:
        return (escape, start_floor), (None, None), goals[clear], None
    if not escapes:
        return (None, None), (None, None), goals, "goal_inside_margin"
    approach, goal_floor, reason = _approach(checker, goals, cfg, rng)
    return (escape, start_floor), (approach, goal_floor), goals, None if approach is not None else reason


def _leave_margin(checker, start: np.ndarray, cfg: ExpertConfig, rng: np.random.Generator):
    """`(escape waypoints, checker at the start's clearance, reason)` for a start inside the margin; waypoints
    None on failure."""
    from lerobot_avoid_everything.expert.escape import escape_path

    lo, hi = C.joint_range(cfg.joint_range_fraction)
    if not ((start >= lo) & (start <= hi)).all():
        return None, None, "start_outside_joint_range"
    if not checker.with_margin(0.0).is_valid(start):
        return None, None, "start_in_collision"
    target = checker.margin + cfg.smoothing_clearance
    return escape_path(checker, start, target, lo, hi, cfg.edge_resolution, rng)


def _approach(checker, goals: np.ndarray, cfg: ExpertConfig, rng: np.random.Generator):
    """`(waypoints into the margin ending at a goal, checker at that goal's clearance, reason)` when every goal
    lies inside the margin: the way out of the margin from the first goal in range and in no contact that has
    one, reversed; waypoints None when none has."""
    from lerobot_avoid_everything.expert.escape import escape_path

    lo, hi = C.joint_range(cfg.joint_range_fraction)
    goals = goals[((goals >= lo) & (goals <= hi)).all(axis=1)]
    if len(goals) == 0:
        return None, None, "goal_outside_joint_range"
    goals = goals[checker.with_margin(0.0).valid_batch(goals)]
    if len(goals) == 0:
        return None, None, "goal_in_collision"
    target = checker.margin + cfg.smoothing_clearance
    reason = "goal_escape_stuck"
    for g in goals:
        path, floor, reason = escape_path(checker, g, target, lo, hi, cfg.edge_resolution, rng)
        if path is not None:
            return path[::-1].copy(), floor, "ok"
    return None, None, reason
