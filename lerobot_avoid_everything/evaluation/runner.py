"""The evaluation runner: a policy checkpoint and the classical baselines on one problem set, in MuJoCo.

Problems come from the split of a generated dataset (first frame of each episode: start, target, scene) or
are sampled fresh from a family and a seed. Every method's executed configurations are judged by
`metrics.judge_trajectory` on the true scene. Policy rollouts are batched: one `select_action` per step for
all unfinished episodes of a batch, through the checkpoint's own LeRobot pre/post-processors.

Two methods roll the checkpoint out: `policy` is the network alone (the paper's protocol, whatever the
checkpoint's `guard` setting says) and `policy_guarded` the same checkpoint through the run-time guard
(`collision.guard`), with how often the guard changed or held a step. From the depth camera every collision is
counted as with seen geometry (a colliding sphere within `metrics.SEEN_WITHIN_M` of a point of the cloud the
policy was given) or unseen, for every method on the same frames.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lerobot_avoid_everything.contract import ENV_CLOUD
from lerobot_avoid_everything.evaluation.metrics import EpisodeMetrics, judge_trajectory, summarize
from lerobot_avoid_everything.policy.loading import load_policy
from lerobot_avoid_everything.sim.env import AvoidEverythingEnv, EpisodeProblem, sample_problem
from lerobot_avoid_everything.task import DEFAULT_FPS, EPISODE_LENGTH, dataset_fps

METHODS = ("policy", "policy_guarded", "expert", "octomap_rrtconnect")
POLICY_METHODS = ("policy", "policy_guarded")


@dataclass
class EvalSettings:
    methods: tuple[str, ...] = ("policy",)
    policy_path: str | None = None
    dataset_root: str | None = None  # problems from this dataset's split ...
    split: str = "test"
    family: str | None = "cubby"  # ... or sampled fresh from this family (None with a dataset)
    num_problems: int = 8
    seed: int = 0
    obs_type: str = "scene"  # "scene" (fully observed) or "depth"
    batch_size: int = 8
    episode_length: int = EPISODE_LENGTH
    fps: int | None = None  # None: the dataset's own (meta/info.json), or task.DEFAULT_FPS for fresh problems
    camera_size: tuple[int, int] = (480, 640)
    expert_time_limit: float = 1.0  # s: the oracle gets ten times the data expert's budget
    octomap_resolution: float = 0.005
    rrtconnect_time_limit: float = 5.0
    render_episodes: int = 2
    device: str = "cpu"
    output_dir: str = "outputs/evaluation"

    def __post_init__(self):
        unknown = set(self.methods) - set(METHODS)
        if unknown:
            raise ValueError(f"unknown method(s) {sorted(unknown)}; choose from {METHODS}")
        for method in set(self.methods) & set(POLICY_METHODS):
            if not self.policy_path:
                raise ValueError(f"method `{method}` needs `policy_path` (a checkpoint's pretrained_model folder)")
        if "octomap_rrtconnect" in self.methods and self.obs_type != "depth":
            raise ValueError("method `octomap_rrtconnect` builds its map from the depth camera: use obs_type='depth'")
        if self.obs_type not in ("scene", "depth"):
            raise ValueError(f"`obs_type` must be 'scene' or 'depth', got {self.obs_type!r}")
        self._check_numbers()
        self._check_resources()
        if self.fps is None:
            self.fps = dataset_fps(self.dataset_root) if self.dataset_root else DEFAULT_FPS
        # Before any method runs: a bad checkpoint or split must not cost the baselines' time first.
        if set(self.methods) & set(POLICY_METHODS):
            from lerobot_avoid_everything.policy.loading import resolve_checkpoint

            self.policy_path = resolve_checkpoint(self.policy_path)
        if self.dataset_root:
            split_range(self.dataset_root, self.split)
        from lerobot_avoid_everything._resources import check_output_apart

        inputs = [Path(p) for p in (self.dataset_root, self.policy_path) if p and Path(p).exists()]
        check_output_apart(
            Path(self.output_dir), [p.resolve() for p in inputs], "output_dir", "a dataset or checkpoint"
        )

    def _check_numbers(self) -> None:
        """Every count, time, size and the device, before any method runs."""
        from lerobot_avoid_everything._cli import check_at_least, check_positive_finite

        check_at_least(
            {"batch_size": self.batch_size, "num_problems": self.num_problems, "episode_length": self.episode_length}, 1
        )
        check_at_least({"seed": self.seed, "render_episodes": self.render_episodes}, 0)
        check_positive_finite(
            {
                "expert_time_limit": self.expert_time_limit,
                "octomap_resolution": self.octomap_resolution,
                "rrtconnect_time_limit": self.rrtconnect_time_limit,
            }
        )
        if len(self.camera_size) != 2 or min(self.camera_size) < 16 or max(self.camera_size) > 4096:
            raise ValueError(f"`camera_size` must be two sizes (H, W) from 16 to 4096 px, got {self.camera_size}")
        if self.fps is not None:
            check_at_least({"fps": self.fps}, 1)
        if self.dataset_root is None:
            from lerobot_avoid_everything.scenes.families import FAMILIES

            if self.family not in FAMILIES:
                raise ValueError(f"`family` must be one of {tuple(FAMILIES)}, got {self.family!r}")
        else:
            self.family = None  # a dataset's problems carry their own family: none is used, none is recorded

    def _check_resources(self) -> None:
        """The output folder, the device and (where a frame is rendered) MuJoCo's backend, before any method
        runs: finding one missing after the baselines' minutes would waste them."""
        from lerobot_avoid_everything._resources import (
            check_device,
            check_output_dir,
            check_rendering,
            resolve_path,
        )

        self.output_dir = str(check_output_dir(self.output_dir, "output_dir"))
        if self.dataset_root is not None:
            self.dataset_root = str(resolve_path(self.dataset_root, "dataset_root"))
        check_device(self.device, "device")
        if self.obs_type == "depth" or (self.render_episodes and set(self.methods) & set(POLICY_METHODS)):
            check_rendering()


# -- problems ------------------------------------------------------------------------------------------------
def dataset_problems(root: str | Path, split: str = "test", limit: int | None = None) -> list[EpisodeProblem]:
    """The first frame of every episode of `split` (episode ranges in meta/info.json) as problems."""
    import pyarrow.parquet as pq

    from lerobot_avoid_everything.data.frames import check_finite, read_frames

    root = Path(root)
    lo, hi = split_range(root, split)
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pydict()
    task_names = dict(zip(tasks["task_index"], tasks["task"], strict=True))
    frames = read_frames(root)
    check_finite(frames, root)
    first = {int(e): i for i, e in enumerate(frames["episode_index"]) if frames["frame_index"][i] == 0}
    problems = []
    for ep in range(lo, hi):
        i = first[ep]
        family, _, problem_type = task_names[int(frames["task_index"][i])].partition("/")
        problems.append(
            EpisodeProblem(
                cuboids=frames["observation.scene.cuboids"][i].astype(np.float64),
                cylinders=frames["observation.scene.cylinders"][i].astype(np.float64).reshape(-1, 9),
                start=frames["observation.state"][i].astype(np.float64),
                target=frames["observation.target"][i].astype(np.float64),
                family=family,
                problem_type=problem_type,
            )
        )
    return problems[:limit] if limit else problems


def split_range(root: str | Path, split: str) -> tuple[int, int]:
    """The episode range `[lo, hi)` of `split` (meta/info.json); `ValueError` for a missing, empty or
    out-of-range split."""
    path = Path(root) / "meta" / "info.json"
    if not path.is_file():
        raise ValueError(f"dataset_root {root} has no meta/info.json: not a LeRobotDataset")
    info = json.loads(path.read_text())
    splits = info.get("splits", {})
    if split not in splits:
        raise ValueError(f"dataset {root} has no split {split!r} (has {sorted(splits)})")
    lo, hi = (int(x) for x in splits[split].split(":"))
    total = int(info.get("total_episodes", hi))
    if not 0 <= lo < hi <= total:
        raise ValueError(
            f"dataset {root}: split {split!r} is episodes {lo}:{hi}, but the dataset holds episodes 0:{total}"
            + (" (an empty split)" if lo >= hi else "")
        )
    return lo, hi


def fresh_problems(family: str, n: int, seed: int) -> list[EpisodeProblem]:
    """`n` problems of `family`, one per scene, reproducible from `seed`."""
    return [sample_problem(family, np.random.default_rng([seed, i])) for i in range(n)]


# -- rollouts ------------------------------------------------------------------------------------------------
def _env(s: EvalSettings, problem: EpisodeProblem, seed: int) -> tuple[AvoidEverythingEnv, dict]:
    env = AvoidEverythingEnv(
        task=problem.family or s.family,
        obs_type=s.obs_type,
        episode_length=s.episode_length,
        fps=s.fps,
        camera_size=s.camera_size,
    )
    obs, _ = env.reset(seed=seed, options={"problem": problem})
    return env, obs


def rollout_policy(
    s: EvalSettings,
    problems: list[EpisodeProblem],
    progress=print,
    guard: bool = False,
    seeds: list[int] | None = None,
    on_runs=None,
) -> list[dict]:
    """Batched closed-loop rollouts of the network alone, or through the run-time guard; per episode the
    executed configurations, the policy time per step, the guard's verdict per step (with `guard`), the cloud
    the policy saw (depth) and, for the first `render_episodes`, the rendered frames. Problem i's env is seeded
    with `seeds[i]` (default `s.seed + i`); `on_runs(runs so far)` is called after every batch."""
    seeds = _seeds(s, problems, seeds)
    import torch
    from lerobot.envs.utils import preprocess_observation

    policy, pre, post = load_policy(s.policy_path, s.device, guard=guard)
    out = []
    for b0 in range(0, len(problems), s.batch_size):
        batch = list(enumerate(problems[b0 : b0 + s.batch_size], start=b0))
        envs, obs = zip(*(_env(s, p, seeds[i]) for i, p in batch), strict=True)
        obs = list(obs)
        qs = [[o["agent_pos"].astype(np.float64)] for o in obs]
        frames = [[e.render()] if i < s.render_episodes else [] for (i, _), e in zip(batch, envs, strict=True)]
        clouds = [o.get(ENV_CLOUD) for o in obs]
        verdicts: list[list[str]] = [[] for _ in envs]
        active = list(range(len(envs)))
        policy_time = 0.0
        for _ in range(s.episode_length):
            if not active:
                break
            stacked = {k: np.stack([obs[j][k] for j in active]) for k in obs[active[0]]}
            t0 = time.perf_counter()
            with torch.inference_mode():
                action = post(policy.select_action(pre(preprocess_observation(stacked))))
            policy_time += time.perf_counter() - t0
            action = action.cpu().numpy()
            for r, j in zip(policy.guard_results or (), active if guard else (), strict=True):
                verdicts[j].append(r.status)
            active = _advance(envs, obs, qs, frames, active, action)
        for env in envs:
            env.close()
        per_step = policy_time / max(1, sum(len(q) - 1 for q in qs))
        for j in range(len(envs)):
            run = {"qs": np.stack(qs[j]), "seconds_per_step": per_step, "frames": frames[j], "cloud": clouds[j]}
            if guard:
                run["guard"] = verdicts[j]
            out.append(run)
        name = "policy_guarded" if guard else "policy"
        progress(f"  {name}: {min(b0 + s.batch_size, len(problems))}/{len(problems)} episodes")
        if on_runs is not None:
            on_runs(out)
    return out


def _seeds(s: EvalSettings, problems: list, seeds: list[int] | None) -> list[int]:
    if seeds is None:
        return [s.seed + i for i in range(len(problems))]
    if len(seeds) != len(problems):
        raise ValueError(f"`seeds` has {len(seeds)} entries for {len(problems)} problems")
    return list(seeds)


def _advance(envs, obs, qs, frames, active: list[int], action: np.ndarray) -> list[int]:
    """One env step of every active episode with its action; the episodes still running."""
    still = []
    for a, j in zip(action, active, strict=True):
        obs[j], _, terminated, truncated, _ = envs[j].step(a)
        qs[j].append(obs[j]["agent_pos"].astype(np.float64))
        if frames[j]:
            frames[j].append(envs[j].render())
        if not (terminated or truncated):
            still.append(j)
    return still


def execute_plan(s: EvalSettings, problem: EpisodeProblem, trajectory: np.ndarray | None, seed: int) -> np.ndarray:
    """The configurations the simulated arm goes through when it is sent `trajectory` one row per step through
    the same env step as the policy, within the same episode length (the start only, with no plan)."""
    env, obs = _env(s, problem, seed)
    qs = [obs["agent_pos"].astype(np.float64)]
    if trajectory is not None:
        for k in range(1, min(len(trajectory), s.episode_length + 1)):
            obs, _, terminated, truncated, _ = env.step(trajectory[k])
            qs.append(obs["agent_pos"].astype(np.float64))
            if terminated or truncated:
                break
    env.close()
    return np.stack(qs)


def rollout_baseline(
    s: EvalSettings,
    method: str,
    problems: list[EpisodeProblem],
    progress=print,
    seeds: list[int] | None = None,
    on_runs=None,
) -> list[dict]:
    """A classical method's plan for each problem, executed through the env (seeds and `on_runs` as in
    `rollout_policy`, `on_runs` after every problem)."""
    from lerobot_avoid_everything.evaluation.baselines import expert_plan, octomap_rrtconnect_plan
    from lerobot_avoid_everything.expert.planner import ExpertConfig

    seeds = _seeds(s, problems, seeds)
    out = []
    for i, p in enumerate(problems):
        seed = seeds[i]
        t0 = time.perf_counter()
        cloud = None  # the oracle plans on the true scene and observes nothing
        if method == "expert":
            oracle = ExpertConfig(time_limit=s.expert_time_limit, check_budget=None)  # a time budget, not data
            result = expert_plan(p, oracle, seed=seed)
        else:
            env, obs = _env(s, p, seed)  # the same randomised camera the policy saw
            points, origin = env.camera_points()
            cloud = obs[ENV_CLOUD]
            env.close()
            result = octomap_rrtconnect_plan(
                p, points, origin, s.octomap_resolution, s.rrtconnect_time_limit, seed=seed
            )
        elapsed = time.perf_counter() - t0
        qs = execute_plan(s, p, result.trajectory, seed)
        out.append(
            {
                "qs": qs,
                "seconds_per_step": None,
                "frames": [],
                "found": result.success,
                "reason": result.reason,
                "planning_s": elapsed,
                "cloud": cloud,
            }
        )
        progress(f"  {method}: {i + 1}/{len(problems)} problems")
        if on_runs is not None:
            on_runs(out)
    return out


# -- the whole evaluation ------------------------------------------------------------------------------------
def evaluate(s: EvalSettings, progress=print) -> dict:
    """Run every method of `s` on the problem set; writes results.json, results.md, plots and GIFs under
    `s.output_dir` and returns the results dictionary. One evaluation at a time holds `s.output_dir`
    (`_resources.folder_lock`). results.json is rewritten after every batch: finished methods under "methods", the
    one running under "running" with the episodes done so far. A problem without an admissible goal (`task.
    choose_goal`) is left out of every method, counted and named under "skipped_problems"."""
    from lerobot_avoid_everything._resources import folder_lock
    from lerobot_avoid_everything.evaluation.report import write_report, write_results

    out_dir = Path(s.output_dir)
    with folder_lock(out_dir, "evaluation", "output_dir"):
        if s.dataset_root:
            problems = dataset_problems(s.dataset_root, s.split, s.num_problems)
        else:
            problems = fresh_problems(s.family, s.num_problems, s.seed)
        problems, seeds, skipped = admissible_problems(s, problems)
        progress(
            f"evaluating {list(s.methods)} on {len(problems)} problems ({s.obs_type} observation)"
            + (f"; {len(skipped)} without an admissible goal left out (see skipped_problems)" if skipped else "")
        )
        results: dict = {"settings": asdict(s), "methods": {}, "skipped_problems": skipped}
        rollouts = {}
        for method in s.methods:
            judged: list[EpisodeMetrics] = []

            def on_runs(runs: list[dict], method: str = method, judged: list = judged) -> None:
                for p, r in zip(problems[len(judged) : len(runs)], runs[len(judged) :], strict=True):
                    judged.append(_judge(p, r))
                results["running"] = {"method": method, "done": len(judged), "of": len(problems)}
                results["running"]["episodes"] = [e.to_dict() for e in judged]
                write_results(results, out_dir)  # the problems done so far survive a crash of this method

            t0 = time.perf_counter()
            if method in POLICY_METHODS:
                runs = rollout_policy(s, problems, progress, method == "policy_guarded", seeds, on_runs)
            else:
                runs = rollout_baseline(s, method, problems, progress, seeds, on_runs)
            wall = time.perf_counter() - t0
            on_runs(runs)
            results.pop("running")
            results["methods"][method] = _entry(s, method, problems, runs, judged, wall)
            rollouts[method] = runs
            write_results(results, out_dir)  # each method's results as soon as it finishes
        write_report(results, rollouts, out_dir, s.fps)
    return results


def _judge(p: EpisodeProblem, r: dict) -> EpisodeMetrics:
    return judge_trajectory(p.cuboids, p.cylinders, p.target, r["qs"], p.family, p.problem_type, r["seconds_per_step"])


def admissible_problems(s: EvalSettings, problems: list[EpisodeProblem]) -> tuple[list, list[int], list[dict]]:
    """The problems whose env finds a goal configuration, the seed each keeps (`s.seed` + its index in the
    whole set, so leaving one out changes no other), and the ones left out, named."""
    from lerobot_avoid_everything.task import NoAdmissibleGoalError

    kept, seeds, skipped = [], [], []
    for i, p in enumerate(problems):
        try:
            env, _ = _env(s, p, s.seed + i)
            env.close()
        except NoAdmissibleGoalError as exc:
            skipped.append({"index": i, "family": p.family, "problem_type": p.problem_type, "reason": str(exc)})
            continue
        kept.append(p)
        seeds.append(s.seed + i)
    if not kept:
        raise NoAdmissibleGoalError(f"no problem of the {len(problems)} has an admissible goal: {skipped[0]['reason']}")
    return kept, seeds, skipped


def _entry(s: EvalSettings, method: str, problems: list, runs: list[dict], episodes: list, wall: float) -> dict:
    """A finished method's results: the summary, by family and type, every episode, and what the method adds."""
    entry = {
        "summary": summarize(episodes),
        "by_group": {
            f"{f}/{t}": summarize([e for e in episodes if (e.family, e.problem_type) == (f, t)])
            for f, t in sorted({(e.family, e.problem_type) for e in episodes})
        },
        "episodes": [e.to_dict() for e in episodes],
        "problems_per_minute": 60.0 * len(problems) / wall,
    }
    if s.obs_type == "depth" and method != "expert":
        _add_seen_collisions(entry, problems, runs)
    if method == "policy_guarded":
        _add_guard_counts(entry, runs)
    if method not in POLICY_METHODS:
        entry["summary"]["plan_found_pct"] = 100.0 * float(np.mean([r["found"] for r in runs]))
        entry["summary"]["found_and_collided_pct"] = (
            100.0 * float(np.mean([e.sphere_collision for e, r in zip(episodes, runs, strict=True) if r["found"]]))
            if any(r["found"] for r in runs)
            else float("nan")
        )
        entry["failures"] = dict(Counter(r["reason"] for r in runs))
    return entry


def _summaries(entry: dict):
    """`(summary dict, its episodes)` for the whole set and each family/type group of a method's entry."""
    yield entry["summary"], entry["episodes"]
    for group, summary in entry["by_group"].items():
        yield summary, [e for e in entry["episodes"] if f"{e['family']}/{e['problem_type']}" == group]


def _add_seen_collisions(entry: dict, problems: list[EpisodeProblem], runs: list[dict]) -> None:
    """Per episode and in the summaries: whether a collision was with geometry the cloud shows, or only with
    geometry it does not."""
    from lerobot_avoid_everything.evaluation.metrics import seen_collisions

    for e, p, r in zip(entry["episodes"], problems, runs, strict=True):
        seen, unseen = seen_collisions(p.cuboids, p.cylinders, r["qs"], r.get("cloud"))
        e["seen_collision"], e["unseen_collision_only"] = seen, unseen and not seen
    for target, eps in _summaries(entry):
        n = max(1, len(eps))
        target["seen_collision_pct"] = 100.0 * sum(e["seen_collision"] for e in eps) / n
        target["unseen_collision_pct"] = 100.0 * sum(e["unseen_collision_only"] for e in eps) / n


def _add_guard_counts(entry: dict, runs: list[dict]) -> None:
    """How often the guard let a step pass, changed it (projected or shortened) or held the arm."""
    from lerobot_avoid_everything.collision.guard import HELD, PROJECTED, SHORTENED
    from lerobot_avoid_everything.results_table import guard_step_pct

    for e, r in zip(entry["episodes"], runs, strict=True):
        counts = Counter(r["guard"])
        e["guard_changed_steps"] = counts[PROJECTED] + counts[SHORTENED]
        e["guard_held_steps"] = counts[HELD]
    for target, eps in _summaries(entry):
        target["guard_changed_step_pct"], target["guard_held_step_pct"] = guard_step_pct(eps)
        target["guard_held_episode_pct"] = 100.0 * sum(e["guard_held_steps"] > 0 for e in eps) / max(1, len(eps))
