"""Expert demonstrations into a LeRobotDataset v3: the library behind `python -m dataset_builders.generate`.

Each scene's split is known before any planning (`scene_split`), so the scenes are grouped into shards of one
split each, of `--scenes-per-shard`, in the order the dataset holds them (train, val, test; scene order within
each). Each shard is planned by one worker (a local process, or a Ray task with `--ray`, on any node of a
cluster: the shard's file comes back to the driver through Ray's object store), which also takes its episodes'
statistics (LeRobot's `compute_episode_stats`), and is saved atomically by the driver as
`<root>.shards/shard_XXXXX.npz`. The build streams: as soon as a shard and every shard before it are saved, the
driver writes its episodes into the dataset (`stream.DatasetStream`), so writing overlaps planning, the driver
holds at most `WRITE_BATCH` episodes at a time, and the end of a build is only metadata.

Scene i always draws from the generator seeded with (seed, i), so the result does not depend on the number of
workers or on interruptions: a killed run (even `kill -9`) rerun with the same arguments skips finished shards
and writes the dataset again from all of them, so no finished episode is lost and none is duplicated. Failed
problems are kept in the shards with their reason and reported in the card and in `meta/avoid_everything.json`.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_avoid_everything._resources import check_repo_id, resolve_path
from lerobot_avoid_everything.contract import MAX_CUBOIDS, MAX_CYLINDERS
from lerobot_avoid_everything.data.stream import (
    EpisodeBatch,
    concat,
    episode_frames,
    episode_stats,
    prepare,
    stack_stats,
    unstack_stats,
)
from lerobot_avoid_everything.data.writer import SPLITS, Episode, check_root, root_lock, write_stream
from lerobot_avoid_everything.scenes.families import FAMILIES
from lerobot_avoid_everything.task import DEFAULT_GOAL_RULE, GOAL_RULES

SHARDS = "shard_[0-9][0-9][0-9][0-9][0-9].npz"  # finished shards, in `<root>.shards`
PARTIAL_SHARDS = "shard_*.tmp.npz"  # a shard being written (renamed to its name when complete)
# How scenes are grouped into shards: of one split each, in the dataset's order (`GenerationConfig.shard_scenes`).
SHARD_LAYOUT = "by_split"
WRITE_BATCH = 256  # episodes the driver gathers from consecutive saved shards into one write


@dataclass
class GenerationConfig:
    # One family, or several separated by commas ("tabletop,cubby"): scene i is then of family i mod n, so a
    # mixed dataset interleaves its families evenly and each episode's `task` names its own family.
    family: str = "cubby"
    num_scenes: int = 4
    problems_per_scene: int = 4
    seed: int = 0
    scenes_per_shard: int = 2
    max_cuboids: int = MAX_CUBOIDS
    max_cylinders: int = MAX_CYLINDERS
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    expert: dict = field(default_factory=dict)  # ExpertConfig fields
    # The rule each episode's goal configuration is chosen by, a key of `task.GOAL_RULES`: the one every rollout is
    # handed (the default), or "nearest", whose demonstrations go around what is in the way (the data to imitate:
    # `task.GOAL_RULES`' comments). Shards of another rule (or of none: earlier builds planned to any of 8 IK
    # solutions, later ones recorded the rule's text) are never resumed into this one.
    goal_rule: str = DEFAULT_GOAL_RULE
    # Recorded, not chosen: shards of another layout (earlier builds mixed the splits in a shard) hold other
    # scenes under the same shard number, so they are never resumed into this one.
    shard_layout: str = SHARD_LAYOUT

    def __post_init__(self) -> None:
        bad = [f for f in self.family.split(",") if f not in FAMILIES]
        if bad or len(set(self.families)) != len(self.families):
            raise ValueError(
                f"`family` must be one of {tuple(FAMILIES)} or distinct ones joined by ',', got {self.family!r}"
            )
        for name, least in (
            ("num_scenes", 1),
            ("problems_per_scene", 1),
            ("scenes_per_shard", 1),
            ("seed", 0),
            ("max_cuboids", 0),
            ("max_cylinders", 0),
        ):
            if getattr(self, name) < least:
                raise ValueError(f"`{name}` must be >= {least}, got {getattr(self, name)}")
        if self.goal_rule not in GOAL_RULES:
            raise ValueError(f"`goal_rule` must be one of {tuple(GOAL_RULES)}, got {self.goal_rule!r}")
        if len(self.split) != 3 or abs(sum(self.split) - 1.0) > 1e-6 or min(self.split) < 0:
            raise ValueError(f"`split` must be three non-negative fractions summing to 1, got {self.split}")

    @property
    def families(self) -> tuple[str, ...]:
        return tuple(self.family.split(","))

    def scene_family(self, scene_index: int) -> str:
        return self.families[scene_index % len(self.families)]

    def shard_scenes(self) -> list[list[int]]:
        """The scenes of each shard: of one split each, train's first, then val's, then test's, in scene order
        within each: the order the dataset holds them, so a shard is written as soon as those before it are."""
        by_split: dict[str, list[int]] = {s: [] for s in SPLITS}
        for i in range(self.num_scenes):
            by_split[scene_split(self.seed, i, self.split)].append(i)
        n = self.scenes_per_shard
        return [scenes[k : k + n] for scenes in by_split.values() for k in range(0, len(scenes), n)]


def scene_split(seed: int, scene_index: int, fractions: tuple[float, float, float]) -> str:
    u = np.random.default_rng([seed, scene_index, 7]).uniform()
    return SPLITS[int(np.searchsorted(np.cumsum(fractions), u, side="right").clip(max=2))]


def _scene_failure(scene_index: int, reason: str) -> dict:
    return {
        "scene_index": scene_index,
        "problem": -1,
        "type": "none",
        "success": False,
        "reason": reason,
        "planning_time": 0.0,
        "smoothing_time": 0.0,
        "length": 0,
    }


def generate_shard(cfg: GenerationConfig, shard: int, scenes: list[int], shard_dir: str) -> dict:
    """Plan the shard's scenes and save them to `shard_dir/shard_XXXXX.npz` atomically; returns its stats."""
    stats, data = plan_shard(cfg, shard, scenes)
    save_shard(Path(shard_dir), shard, data)
    return stats


def save_shard(shard_dir: Path, shard: int, data: bytes) -> None:
    """A shard's file, written atomically: it is either complete or absent."""
    path = shard_dir / f"shard_{shard:05d}.npz"
    tmp = path.with_suffix(".tmp.npz")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def plan_shard(cfg: GenerationConfig, shard: int, scenes: list[int]) -> tuple[dict, bytes]:
    """Plan the shard's `scenes` (`cfg.shard_scenes()[shard]`): `(stats, the shard file's bytes)`, the file
    holding the trajectories and each episode's LeRobot statistics. Writes nothing, so it runs wherever a worker
    is (a Ray node without access to the driver's disk) and the driver saves what comes back."""
    import torch

    # One planner per core. With `workers=1` the shard is planned in the caller's process, which gets its own
    # thread count back (an evaluation or a training after the build would otherwise run on one thread).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _plan_shard(cfg, shard, scenes)
    finally:
        torch.set_num_threads(threads)


def _plan_shard(cfg: GenerationConfig, shard: int, scenes: list[int]) -> tuple[dict, bytes]:
    import io

    from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
    from lerobot_avoid_everything.expert import ExpertConfig, ExpertResult, solve
    from lerobot_avoid_everything.scenes import sample_scene_and_problems
    from lerobot_avoid_everything.task import NoAdmissibleGoalError, choose_goal, observed_checker

    expert_cfg = ExpertConfig(**cfg.expert)
    records: list[dict] = []
    scene_rows: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    solved: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (trajectory, target, goal) in record order
    for scene_index in scenes:
        rng = np.random.default_rng([cfg.seed, scene_index])
        try:
            family = cfg.scene_family(scene_index)
            scene, problems = sample_scene_and_problems(family, rng, cfg.problems_per_scene, expert_cfg.margin)
        except RuntimeError as exc:  # no acceptable scene for this index: record it, never drop it silently
            records.append(_scene_failure(scene_index, f"no_scene: {exc}"))
            continue
        cub, cyl = scene.arrays()
        if len(cub) > cfg.max_cuboids or len(cyl) > cfg.max_cylinders:
            records.append(
                _scene_failure(scene_index, f"too_many_primitives: {len(cub)} cuboids, {len(cyl)} cylinders")
            )
            continue
        checker = PlannerCollisionChecker(cub, cyl, margin=expert_cfg.margin)
        goal_checker = observed_checker(cub, cyl)  # the scene is fully observed here
        scene_rows[scene_index] = cub, cyl
        for k, problem in enumerate(problems):
            expert_cfg.seed = int(rng.integers(2**31 - 1))
            try:
                goal = choose_goal(problem.target_pose, problem.start, goal_checker, cfg.goal_rule)
            except NoAdmissibleGoalError:
                result = ExpertResult(False, "no_admissible_goal", None, 0.0, 0.0)
            else:
                # The one goal of the rule, not any of the target's solutions: the data then agrees with the goal
                # every rollout hands the policy. A problem whose chosen goal the expert cannot reach is dropped
                # (kept in the records with its reason), never planned to another solution.
                result = solve(checker, problem.start, goal[None], expert_cfg, rng)
            if result.success:
                solved.append((result.trajectory, problem.target_pose, goal))
            records.append(
                {
                    "scene_index": scene_index,
                    "problem": k,
                    "type": problem.problem_type,
                    "success": result.success,
                    "reason": result.reason,
                    "planning_time": result.planning_time,
                    "smoothing_time": result.smoothing_time,
                    "time_capped": result.time_capped,
                    "length": int(len(result.trajectory)) if result.success else 0,
                }
            )
    arrays = _pack(scene_rows, solved)
    # The episodes' statistics are LeRobot's (`compute_episode_stats`), taken here beside the planning so that
    # the driver, which writes every shard, only places them.
    frames = [
        episode_frames(e, expert_cfg.fps, cfg.max_cuboids, cfg.max_cylinders) for e in _episodes(cfg, records, arrays)
    ]
    arrays.update(stack_stats([episode_stats(f, cfg.max_cuboids, cfg.max_cylinders) for f in frames]))
    params = np.array(json.dumps(asdict(cfg)))  # each shard says what it was made with (resumes check it)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, records=np.array(json.dumps(records)), params=params, **arrays)
    stats = {
        "shard": shard,
        "solved": sum(r["success"] for r in records),
        "problems": len(records),
        "finished_at": time.time(),  # the build's planning time ends with its last shard's (nodes' clocks agree)
    }
    return stats, buffer.getvalue()


def _pack(scene_rows: dict[int, tuple[np.ndarray, np.ndarray]], solved: list[tuple]) -> dict[str, np.ndarray]:
    """A shard's arrays as a few members (each member of an npz costs a read): the scenes' rows and the solved
    problems' trajectories, one after the other with their counts, and their targets and goals."""
    lengths = np.array([len(t) for t, _, _ in solved], dtype=np.int64)
    return {
        "scene_index": np.array(list(scene_rows), dtype=np.int64),
        "scene_cuboid_rows": np.array([len(c) for c, _ in scene_rows.values()], dtype=np.int64),
        "scene_cylinder_rows": np.array([len(c) for _, c in scene_rows.values()], dtype=np.int64),
        "cuboids": np.concatenate([c for c, _ in scene_rows.values()] or [np.zeros((0, 10))]).astype(np.float32),
        "cylinders": np.concatenate([c for _, c in scene_rows.values()] or [np.zeros((0, 9))]).astype(np.float32),
        "trajectory_lengths": lengths,
        "trajectories": np.concatenate([t for t, _, _ in solved] or [np.zeros((0, 7))]).astype(np.float32),
        "targets": np.array([p for _, p, _ in solved], dtype=np.float32).reshape(-1, 7),
        "goals": np.array([g for _, _, g in solved], dtype=np.float32).reshape(-1, 7),
    }


def _split_rows(values: np.ndarray, counts: np.ndarray) -> list[np.ndarray]:
    return np.split(values, np.cumsum(counts)[:-1]) if len(counts) else []


def _episodes(cfg: GenerationConfig, records: list[dict], data) -> list[Episode]:
    """The solved problems of a shard's `records` as episodes, from its arrays (`_pack`, or its npz file)."""
    scenes = [int(i) for i in data["scene_index"]]
    cuboids = dict(zip(scenes, _split_rows(data["cuboids"], data["scene_cuboid_rows"]), strict=True))
    cylinders = dict(zip(scenes, _split_rows(data["cylinders"], data["scene_cylinder_rows"]), strict=True))
    trajectories = _split_rows(data["trajectories"], data["trajectory_lengths"])
    targets, goals = data["targets"], data["goals"]
    split_of = {i: scene_split(cfg.seed, i, cfg.split) for i in scenes}
    episodes = []
    for r in records:
        if not r["success"]:  # failed problems and scenes stay in the records, with their reason
            continue
        i, e = r["scene_index"], len(episodes)
        episodes.append(
            Episode(
                trajectory=trajectories[e],
                target=targets[e],
                goal=goals[e],
                cuboids=cuboids[i],
                cylinders=cylinders[i],
                task=f"{cfg.scene_family(i)}/{r['type']}",
                split=split_of[i],
                scene_index=i,
            )
        )
    return episodes


def read_shard(cfg: GenerationConfig, path: Path, fps: int) -> tuple[EpisodeBatch, list[dict]]:
    """A saved shard as the batch the dataset stream writes (its statistics as the worker took them), and its
    records (every problem, solved or not)."""
    with np.load(path) as data:
        records = json.loads(str(data["records"]))
        stats = unstack_stats(data) if "stats" in data.files else None  # absent: no problem of it was solved
        return prepare(_episodes(cfg, records, data), fps, cfg.max_cuboids, cfg.max_cylinders, stats), records


def _run_local(cfg: GenerationConfig, todo: dict[int, list[int]], shard_dir: Path, workers: int):
    """Plan the `todo` shards (number -> scenes) on local processes, yielding each one's stats once it is saved."""
    import multiprocessing as mp

    if workers <= 1:
        for shard, scenes in todo.items():
            yield generate_shard(cfg, shard, scenes, str(shard_dir))
        return
    with mp.get_context("spawn").Pool(workers) as pool:
        jobs = [(cfg, shard, scenes, str(shard_dir)) for shard, scenes in todo.items()]
        yield from pool.imap_unordered(_shard_task, jobs)


def _shard_task(args: tuple) -> dict:
    return generate_shard(*args)


NODES = "nodes.jsonl"  # in the shard folder: which Ray node planned each shard, one line per shard


def _plan_on_node(cfg: GenerationConfig, shard: int, scenes: list[int]) -> tuple[dict, bytes, str]:
    import ray

    stats, data = plan_shard(cfg, shard, scenes)
    return stats, data, ray.get_runtime_context().get_node_id()


def _run_ray(cfg: GenerationConfig, todo: dict[int, list[int]], shard_dir: Path, workers: int, address: str | None):
    """Each shard a Ray task wherever the cluster has a CPU; its file comes back through the object store and
    the driver saves it as it arrives (yielding its stats), so a worker node needs no access to `--root` and a
    killed run keeps every shard that arrived. Which node planned it is appended to `nodes.jsonl`: one line per
    shard, never the whole table again."""
    import ray

    ray.init(
        address=address,
        num_cpus=None if address else workers,
        include_dashboard=False,
        ignore_reinit_error=True,
        log_to_driver=False,
    )
    try:
        task = ray.remote(num_cpus=1)(_plan_on_node)
        pending = [task.remote(cfg, shard, scenes) for shard, scenes in todo.items()]
        with open(shard_dir / NODES, "a") as nodes:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                stats, data, node = ray.get(done[0])
                save_shard(shard_dir, stats["shard"], data)
                nodes.write(json.dumps({"shard": stats["shard"], "node": node}) + "\n")
                nodes.flush()
                yield stats
    finally:
        ray.shutdown()


def _shards_by_node(shard_dir: Path) -> dict[str, int] | None:
    """How many shards each node planned, by the last line of each shard (a line cut by a kill is skipped)."""
    path = shard_dir / NODES
    if not path.exists():
        return None
    node_of = {}
    for line in path.read_text().splitlines():
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        node_of[entry["shard"]] = entry["node"]
    return dict(Counter(node_of.values()))


class _Progress:
    def __init__(self, total: int, already: int):
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=already, desc="shards", unit="shard")
        self.solved = self.problems = self.episodes_written = 0
        self.t0 = time.perf_counter()

    def update_with(self, stats: dict) -> None:
        self.solved += stats["solved"]
        self.problems += stats["problems"]
        self.written(0)
        self.bar.update(1)

    def written(self, episodes: int) -> None:
        self.episodes_written += episodes
        self.bar.set_postfix(
            solved=f"{self.solved}/{self.problems}",
            rate=f"{self.solved / max(time.perf_counter() - self.t0, 1e-9):.2f}/s",
            written=self.episodes_written,
        )

    def close(self) -> None:
        self.bar.close()


class _Summary:
    """The build's statistics over every shard's records, folded in shard by shard (never all held at once)."""

    def __init__(self) -> None:
        self.problems = self.solved = self.scenes_without_problems = self.time_capped = 0
        self.time_s = 0.0
        self.length_sum = self.max_length = 0
        self.failures: Counter = Counter()

    def add(self, records: list[dict]) -> None:
        for r in records:
            if r["problem"] < 0:
                self.scenes_without_problems += 1
                continue
            self.problems += 1
            self.time_s += r["planning_time"] + r["smoothing_time"]
            # Problems whose planning the time cap ended before the check budget: not reproducible elsewhere.
            self.time_capped += bool(r.get("time_capped"))
            if r["success"]:
                self.solved += 1
                self.length_sum += r["length"]
                self.max_length = max(self.max_length, r["length"])
            else:
                self.failures[r["reason"]] += 1

    def result(self) -> dict:
        return {
            "problems": self.problems,
            "solved": self.solved,
            "solve_rate": self.solved / max(self.problems, 1),
            "failures": dict(self.failures),
            "mean_time_per_problem_s": self.time_s / self.problems if self.problems else 0.0,
            "mean_length": self.length_sum / self.solved if self.solved else 0.0,
            "max_length": self.max_length,
            "scenes_without_problems": self.scenes_without_problems,
            "time_capped_problems": self.time_capped,
        }


def render_card(cfg: GenerationConfig, repo_id: str, stats: dict, splits: dict, fps: int) -> str:
    from string import Template

    import hub_cards

    template = Path(hub_cards.__file__).resolve().parent / "dataset_card.md"
    return Template(template.read_text()).substitute(
        repo_id=repo_id,
        family=cfg.family,
        generation=json.dumps(asdict(cfg), indent=2),
        stats=json.dumps(stats, indent=2),
        splits=json.dumps(splits),
        fps=fps,
        solve_rate=f"{100 * stats['solve_rate']:.1f}",
        episodes=stats["solved"],
        goal_rule=f"`{cfg.goal_rule}`, {GOAL_RULES[cfg.goal_rule]}",
    )


def build(
    cfg: GenerationConfig,
    root: Path,
    repo_id: str,
    workers: int = 1,
    use_ray: bool = False,
    ray_address: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
    timing: dict | None = None,
) -> dict:
    """Generate (or resume) and write the dataset; returns the summary written to meta/avoid_everything.json.

    Before any planning: the expert settings are validated, `root` must be new, empty or this builder's dataset
    of the same parameters (`overwrite` replaces anything), the shard folder must hold only shards of these
    parameters, and no other writer may be using the root (`root_lock`, held for the whole build). `timing`, when
    given, receives the wall time, the planning time (until the last shard planned by this run was finished),
    the driver's CPU time spent reading shards and writing them, and the driver's peak resident memory."""
    import resource

    from lerobot_avoid_everything.expert import ExpertConfig

    t0 = time.perf_counter()
    expert_cfg = ExpertConfig(**cfg.expert)
    _check_scene_rows(cfg)
    check_repo_id(repo_id, "repo_id")
    root = resolve_path(root, "root")  # symlinks too: the lock and the shard folder belong to the real folder
    params = json.loads(json.dumps(asdict(cfg)))  # as stored (tuples become lists)
    check_root(root, params, overwrite)
    shard_dir = root.parent / f"{root.name}.shards"
    shards = cfg.shard_scenes()
    summary_stats = _Summary()
    clock = {"planning_s": 0.0, "writing_cpu_s": 0.0}
    with root_lock(root, "generate"):
        shard_dir.mkdir(parents=True, exist_ok=True)
        # A shard being written when a run was killed is incomplete (it becomes a shard only by the atomic rename):
        # nobody else writes here while the lock is held, so it is dropped and its scenes are planned again.
        for partial in shard_dir.glob(PARTIAL_SHARDS):
            partial.unlink()
        _check_shards(shard_dir, params)
        (shard_dir / "generation.json").write_text(json.dumps(params, indent=2))
        saved = {s for s in range(len(shards)) if (shard_dir / f"shard_{s:05d}.npz").exists()}
        todo = {s: scenes for s, scenes in enumerate(shards) if s not in saved}
        if use_ray:
            planned = _run_ray(cfg, todo, shard_dir, workers, ray_address)
        else:
            planned = _run_local(cfg, todo, shard_dir, workers)

        def finish(folder: Path, stream) -> None:
            stats = summary_stats.result()
            summary.update(
                generation=params,
                expert=expert_cfg.to_dict(),
                statistics=stats,
                **({"ray_shards_by_node": _shards_by_node(shard_dir)} if use_ray else {}),
                splits=stream.splits,
                episode_scene_index=stream.scene_index.tolist(),
            )
            (folder / "meta" / "avoid_everything.json").write_text(json.dumps(summary, indent=2))
            (folder / "README.md").write_text(render_card(cfg, repo_id, stats, stream.splits, expert_cfg.fps))

        summary: dict = {}
        write_stream(
            root,
            repo_id,
            expert_cfg.fps,
            cfg.max_cuboids,
            cfg.max_cylinders,
            _in_order(cfg, shard_dir, len(shards), saved, planned, expert_cfg.fps, summary_stats, clock),
            params,
            overwrite,
            finish=finish,
        )
    if timing is not None:
        timing.update(
            clock,
            wall_s=time.perf_counter() - t0,
            driver_peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            episodes=summary_stats.solved,
        )
    return summary


def _in_order(cfg, shard_dir: Path, total: int, saved: set[int], planned, fps: int, summary: _Summary, clock: dict):
    """The saved shards' episodes, in shard order, each as soon as it and every shard before it are saved (`saved`
    grows as `planned` yields each finished shard's stats): the batches the build's dataset stream writes."""
    bar = _Progress(total, len(saved))
    start = time.time()
    try:
        written = 0
        for stats in itertools.chain([None], planned):
            if stats is not None:
                saved.add(stats["shard"])
                # When the worker finished it (not when the driver, busy writing, took it in).
                clock["planning_s"] = max(clock["planning_s"], stats["finished_at"] - start)
                bar.update_with(stats)
            while written in saved:
                t = time.process_time()  # the driver's CPU: the planning workers share the machine
                # The saved shards from here on, up to WRITE_BATCH episodes: one write for several small shards (a
                # write has a fixed cost), never more than that many episodes held.
                ready = []
                while written in saved and sum(len(b.lengths) for b in ready) < WRITE_BATCH:
                    batch, records = read_shard(cfg, shard_dir / f"shard_{written:05d}.npz", fps)
                    summary.add(records)
                    ready.append(batch)
                    written += 1
                batch = concat(ready)
                yield batch  # the stream writes it before it asks for the next
                clock["writing_cpu_s"] += time.process_time() - t
                bar.written(len(batch.lengths))
    finally:
        bar.close()
    if not summary.solved:
        raise RuntimeError(f"no problem was solved ({summary.result()['failures']}); nothing to write")


def _check_scene_rows(cfg: GenerationConfig, probes: int = 32) -> None:
    """`max_cuboids`/`max_cylinders` hold the families' scenes: probed on the first scenes of each family (scene
    sampling only, no planning), so a too-small padding fails now rather than after the planning."""
    from lerobot_avoid_everything.scenes.families import FAMILIES

    for family in cfg.families:
        sample_scene = FAMILIES[family][0]
        most = np.zeros(2, dtype=int)
        for i in range(probes):
            scene = sample_scene(np.random.default_rng([cfg.seed, i, 11]))
            most = np.maximum(most, (len(scene.cuboids), len(scene.cylinders)))
        for name, have, need in (("cuboids", cfg.max_cuboids, most[0]), ("cylinders", cfg.max_cylinders, most[1])):
            if have < need:
                raise ValueError(f"--max-{name} {have} is too small for {family} scenes (up to {need} {name} seen)")


def _check_shards(shard_dir: Path, params: dict) -> None:
    """Every shard already in `shard_dir` was made with `params` (each shard carries its own copy)."""
    manifest = shard_dir / "generation.json"
    if manifest.exists() and _read_json(manifest, "the shard folder's parameters") != params:
        raise ValueError(
            f"{shard_dir} holds shards of other generation parameters ({manifest}); use another --root or delete it"
        )
    for path in sorted(shard_dir.glob(SHARDS)):
        made_with = _shard_params(path)
        if made_with != params:
            what = (
                "no recorded parameters"
                if made_with is None
                else "other " + ", ".join(sorted(k for k in params if made_with.get(k) != params[k]))
            )
            raise ValueError(
                f"shard {path} was made with {what}; nothing was planned:"
                " use another --root or delete that shard folder"
            )


def _read_json(path: Path, what: str):
    try:
        return json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} ({what}) is not valid JSON ({exc}): delete it to start that folder over") from None


def _shard_params(path: Path) -> dict | None:
    """The parameters a shard file records; a truncated or corrupt one named, with what to do."""
    import zipfile

    try:
        with np.load(path) as data:
            return json.loads(str(data["params"])) if "params" in data.files else None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(
            f"shard {path} is truncated or corrupt ({type(exc).__name__}: {' '.join(str(exc).split())[:80]});"
            " delete it and rerun: its scenes are planned again"
        ) from None


def push(root: Path, repo_id: str, private: bool = False) -> None:
    """Upload the dataset and replace LeRobot's generic card with the generated one."""
    from huggingface_hub import HfApi
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(repo_id, root=root)
    ds.push_to_hub(private=private, tags=["avoid-everything", "motion-planning", "franka-panda"])
    HfApi().upload_file(
        path_or_fileobj=str(Path(root) / "README.md"), path_in_repo="README.md", repo_id=repo_id, repo_type="dataset"
    )
