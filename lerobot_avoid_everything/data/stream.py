"""LeRobot v3 files written a batch of episodes at a time: the writer behind every dataset this project makes.

LeRobot's recording path (`add_frame`, then `save_episode`) builds a `datasets.Dataset` per episode and rewrites
`info.json` and `stats.json` after each one (benchmarks/RESULTS.md "data_scale" times both). This writer makes
the same files from whole arrays (tests/dataset_builders/test_stream.py compares the two column by column):
- a batch's frames are one Arrow table in the schema LeRobot derives from the features
  (`get_hf_features_from_features`), one row group per episode as LeRobot writes them, in files of LeRobot's
  `data_path` that roll over at `data_files_size_in_mb` by `update_chunk_file_indices`;
- each episode's statistics are LeRobot's `compute_episode_stats`, taken where the episode is made (`prepare`:
  in the planning worker for generate, beside the planning), except for the three columns that depend on the
  episode's place in the dataset (`index`, `episode_index`, `task_index`), whose statistics the stream takes
  (with the same function) when it writes the episode. (Shifting statistics taken at 0 would not do: LeRobot's
  quantiles come from a histogram whose bins do not shift with the values.) Those of `task_index` depend only on
  the task and the episode's length, so each pair's are taken once;
- the episode table's rows are written, and their statistics folded into the dataset's by LeRobot's
  `aggregate_stats`, `FLUSH_EPISODES` at a time; tasks are registered by LeRobot's `save_episode_tasks`;
  `info.json` and `stats.json` are written once, by LeRobot's `write_info` and `write_stats`, when the stream
  closes.
The stream holds one batch and at most `FLUSH_EPISODES` rows, so its memory does not grow with the dataset.
Episodes arrive split by split (train, val, test): each split is a contiguous range, recorded in `info.json`
under `splits`.
"""

from __future__ import annotations

import json
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_avoid_everything.contract import OBS_GOAL, OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS, OBS_TARGET
from lerobot_avoid_everything.geometry.scene import CUBOID_DIM, CYLINDER_DIM
from lerobot_avoid_everything.robot.constants import JOINT_NAMES

SPLITS = ("train", "val", "test")
ROBOT_TYPE = "franka_panda"
# The columns whose values depend on where an episode lands in the dataset: the stream takes their statistics.
PLACED = ("index", "episode_index", "task_index")
UNIQUE_PLACED = ("index", "episode_index")  # each episode's own values; a task's are shared (`_task_stats`)
FLUSH_EPISODES = 256  # episode-table rows (and their statistics) buffered before they are written (folded)
# LeRobot's size of a data file, here 10 MB, not its 100: a parquet writer holds the metadata of every row group of
# its open file (~10 kB each, one per episode), which at 100 MB (~25,000 episodes) is ~250 MB of the driver's
# memory. 10 MB files (~2,500 episodes) hold it to ~25 MB; 3.27 M episodes are then ~1,300 files.
DATA_FILE_MB = 10


@dataclass
class Episode:
    trajectory: np.ndarray  # (T, 7) rad
    target: np.ndarray  # (7,) xyz + wxyz
    cuboids: np.ndarray  # (K', 10) rows of this scene (padded when written)
    cylinders: np.ndarray  # (M', 9)
    task: str  # "<family>/<problem type>"
    split: str = "train"
    scene_index: int = -1
    # (7,) rad, the goal configuration of the problem (`task.choose_goal`); None: the trajectory's last state,
    # where the expert ended (converted reference data, whose rule is unknown).
    goal: np.ndarray | None = None


def features(max_cuboids: int, max_cylinders: int) -> dict:
    joints = list(JOINT_NAMES)
    return {
        OBS_STATE: {"dtype": "float32", "shape": (7,), "names": joints},
        OBS_TARGET: {"dtype": "float32", "shape": (7,), "names": ["x", "y", "z", "qw", "qx", "qy", "qz"]},
        OBS_GOAL: {"dtype": "float32", "shape": (7,), "names": joints},
        OBS_SCENE_CUBOIDS: {"dtype": "float32", "shape": (max_cuboids, CUBOID_DIM), "names": None},
        OBS_SCENE_CYLINDERS: {"dtype": "float32", "shape": (max_cylinders, CYLINDER_DIM), "names": None},
        ACTION: {"dtype": "float32", "shape": (7,), "names": joints},
    }


def _pad(rows: np.ndarray, n: int, width: int, name: str) -> np.ndarray:
    rows = np.asarray(rows, dtype=np.float32).reshape(-1, width)
    if len(rows) > n:
        raise ValueError(f"a scene has {len(rows)} {name} rows but the dataset holds {n}; raise --max-{name}")
    out = np.zeros((n, width), dtype=np.float32)
    out[: len(rows)] = rows
    return out


def episode_frames(episode, fps: int, max_cuboids: int, max_cylinders: int) -> dict[str, np.ndarray]:
    """One episode's frames, as LeRobot's `save_episode` stacks them: frame t holds the state at t and, as the
    action, the state at t + 1 (the last frame's action repeats its state: "stay"); target, goal and scene repeat
    on every frame. The placed columns (`PLACED`) start at 0. `timestamp` is float64 here, as LeRobot's statistics
    see it (it is stored as float32)."""
    traj = np.asarray(episode.trajectory, dtype=np.float32)
    n = len(traj)
    # One frame has no motion, and LeRobot's statistics of a single frame take another shape (it cannot
    # aggregate them with the others').
    if traj.ndim != 2 or traj.shape[1] != 7 or n < 2:
        raise ValueError(f"an episode's trajectory must be (T >= 2, 7), got {traj.shape}")
    goal = traj[-1] if episode.goal is None else np.asarray(episode.goal, dtype=np.float32)
    constant = {  # one value per episode, on every frame
        OBS_TARGET: np.asarray(episode.target, dtype=np.float32),
        OBS_GOAL: goal,
        OBS_SCENE_CUBOIDS: _pad(episode.cuboids, max_cuboids, CUBOID_DIM, "cuboids"),
        OBS_SCENE_CYLINDERS: _pad(episode.cylinders, max_cylinders, CYLINDER_DIM, "cylinders"),
    }
    frames = {k: np.broadcast_to(v, (n, *v.shape)) for k, v in constant.items()}
    # In the order of the features: LeRobot's statistics, hence the episode table's columns, follow it.
    frames = {OBS_STATE: traj, **frames, ACTION: np.concatenate([traj[1:], traj[-1:]])}
    frame_index = np.arange(n, dtype=np.int64)
    return {
        **frames,
        "timestamp": frame_index / fps,
        "frame_index": frame_index,
        "episode_index": np.zeros(n, dtype=np.int64),
        "index": frame_index.copy(),
        "task_index": np.zeros(n, dtype=np.int64),
    }


def _all_features(max_cuboids: int, max_cylinders: int) -> dict:
    from lerobot.utils.constants import DEFAULT_FEATURES

    return {**features(max_cuboids, max_cylinders), **DEFAULT_FEATURES}


def episode_stats(frames: dict[str, np.ndarray], max_cuboids: int, max_cylinders: int) -> dict:
    """LeRobot's `compute_episode_stats` of one episode's frames (`episode_frames`), but for the `PLACED` columns
    (the stream's, when it writes the episode)."""
    from lerobot.datasets.compute_stats import compute_episode_stats

    unplaced = {k: v for k, v in frames.items() if k not in PLACED}
    return compute_episode_stats(unplaced, _all_features(max_cuboids, max_cylinders))


@dataclass
class EpisodeBatch:
    """Episodes ready to write: their frames, one after the other (`episode_frames`, each placed at 0), each
    one's length, task, split, scene and statistics (`episode_stats`)."""

    frames: dict[str, np.ndarray]  # key -> (sum of lengths, *shape)
    lengths: np.ndarray  # (episodes,) int64
    tasks: list[str]
    splits: list[str]
    scene_index: list[int]
    stats: list[dict]


def prepare(episodes, fps: int, max_cuboids: int, max_cylinders: int, stats: list[dict] | None = None) -> EpisodeBatch:
    """`EpisodeBatch` of `Episode`s; their statistics are computed here unless given (`stack_stats` of a shard)."""
    each = [episode_frames(e, fps, max_cuboids, max_cylinders) for e in episodes]
    if stats is None:
        stats = [episode_stats(f, max_cuboids, max_cylinders) for f in each]
    elif len(stats) != len(each):
        raise ValueError(f"{len(stats)} episode statistics given for {len(each)} episodes")
    frames = {k: np.concatenate([f[k] for f in each]) for k in each[0]} if each else {}
    return EpisodeBatch(
        frames,
        np.array([len(f["index"]) for f in each], dtype=np.int64),
        [e.task for e in episodes],
        [e.split for e in episodes],
        [e.scene_index for e in episodes],
        stats,
    )


def stack_stats(stats: list[dict]) -> dict[str, np.ndarray]:
    """Episode statistics as two arrays, what a shard file stores (two members read, not one per statistic):
    `stats`, one float64 row per episode, and `stats_layout`, the JSON of each statistic's key, name, shape and
    dtype. `unstack_stats` is its inverse, exactly (float32 and int64 values survive float64)."""
    if not stats:
        return {}
    layout = [[k, s, list(np.shape(v)), np.asarray(v).dtype.str] for k in stats[0] for s, v in stats[0][k].items()]
    rows = np.stack([np.concatenate([np.ravel(e[k][s]).astype(np.float64) for k, s, _, _ in layout]) for e in stats])
    return {"stats": rows, "stats_layout": np.array(json.dumps(layout))}


def unstack_stats(arrays) -> list[dict]:
    layout, rows = json.loads(str(arrays["stats_layout"])), np.asarray(arrays["stats"])
    by_key: dict[str, dict[str, np.ndarray]] = {}  # key -> statistic -> (episodes, *shape)
    col = 0
    for key, stat, shape, dtype in layout:
        size = int(np.prod(shape))
        by_key.setdefault(key, {})[stat] = rows[:, col : col + size].astype(dtype).reshape(len(rows), *shape)
        col += size
    out: list[dict] = [{} for _ in range(len(rows))]
    for key, by_stat in by_key.items():
        names = list(by_stat)
        for episode, values in zip(out, zip(*by_stat.values(), strict=True), strict=True):
            episode[key] = dict(zip(names, values, strict=True))
    return out


def concat(batches: list[EpisodeBatch]) -> EpisodeBatch:
    """One batch of several, in order (fewer, larger writes)."""
    batches = [b for b in batches if len(b.lengths)]
    if len(batches) == 1:
        return batches[0]
    if not batches:
        return EpisodeBatch({}, np.zeros(0, dtype=np.int64), [], [], [], [])
    return EpisodeBatch(
        {k: np.concatenate([b.frames[k] for b in batches]) for k in batches[0].frames},
        np.concatenate([b.lengths for b in batches]),
        *([x for b in batches for x in getattr(b, name)] for name in ("tasks", "splits", "scene_index", "stats")),
    )


class DatasetStream:
    """A LeRobotDataset v3 being written at `folder` (new), batch by batch (`append`), closed by `close`.
    `data_files_size_in_mb` is LeRobot's size of a data file (`DATA_FILE_MB`)."""

    def __init__(
        self,
        folder: Path,
        repo_id: str,
        fps: int,
        max_cuboids: int,
        max_cylinders: int,
        data_files_size_in_mb: float = DATA_FILE_MB,
    ):
        import datasets
        import pyarrow.parquet  # noqa: F401  (imported now, not at the first episode: the first batch is timed)
        from lerobot.datasets.compute_stats import aggregate_stats  # noqa: F401
        from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
        from lerobot.datasets.feature_utils import get_hf_features_from_features
        from lerobot.datasets.utils import DEFAULT_EPISODES_PATH

        datasets.disable_progress_bars()
        self.meta = LeRobotDatasetMetadata.create(
            **_create_args(folder, repo_id, fps, max_cuboids, max_cylinders),
            data_files_size_in_mb=data_files_size_in_mb,
        )
        self.root = Path(folder)
        self.schema = get_hf_features_from_features(self.meta.features).arrow_schema
        self.stats: dict | None = None
        self._pending_stats: list[dict] = []  # folded into `stats` FLUSH_EPISODES at a time
        self._pending_rows: list[dict] = []  # episode-table rows, written FLUSH_EPISODES at a time
        self._task_index: dict[str, int] = {}
        self._task_stats_cache: dict[tuple[int, int], dict] = {}
        self.finite = True
        self.split_counts = dict.fromkeys(SPLITS, 0)
        self.scene_index = array("q")  # each episode's scene: 8 bytes an episode, not a Python int's 36
        self.frames_written = 0
        self.splits: dict[str, str] = {}
        # Dictionary encoding where values repeat within an episode (its row group), column statistics (min, max:
        # what a reader's filter skips row groups by) on the integer columns: the frames' values are LeRobot's;
        # its writer's blanket settings cost twice the time on 26-frame row groups and make larger files.
        leaves = [f"{k}.list.element" for k in (OBS_TARGET, OBS_GOAL)]
        leaves += [f"{k}.list.element.list.element" for k in (OBS_SCENE_CUBOIDS, OBS_SCENE_CYLINDERS)]
        self._data = _RollingParquet(
            self.root,
            self.meta.data_path,
            self.meta.chunks_size,
            self.meta.data_files_size_in_mb,
            use_dictionary=[*leaves, "episode_index", "task_index"],
            write_statistics=["episode_index", "index", "frame_index", "task_index"],
        )
        self._episodes = _RollingParquet(
            self.root,
            DEFAULT_EPISODES_PATH,
            self.meta.chunks_size,
            self.meta.data_files_size_in_mb,
        )

    @property
    def episodes_written(self) -> int:
        return sum(self.split_counts.values())

    def append(self, batch: EpisodeBatch) -> None:
        """Write the batch's episodes after those written so far (its splits must not go back: train, val, test)."""
        from lerobot.datasets.compute_stats import compute_episode_stats

        n = len(batch.lengths)
        if not n:
            return
        self._check_split_order(batch.splits)
        new_tasks = [t for t in dict.fromkeys(batch.tasks) if t not in self._task_index]
        if new_tasks:
            self.meta.save_episode_tasks(new_tasks)
            self._task_index.update({t: self.meta.get_task_index(t) for t in new_tasks})
        first_episode, first_frame = self.episodes_written, self.frames_written
        starts = first_frame + np.concatenate([[0], np.cumsum(batch.lengths)[:-1]])
        task_index = [self._task_index[t] for t in batch.tasks]
        table, placed_columns = self._table(batch, first_episode, task_index)
        for e in range(n):
            length, start = int(batch.lengths[e]), int(starts[e])
            rel = slice(start - first_frame, start - first_frame + length)
            stats = {
                **batch.stats[e],
                **compute_episode_stats({k: placed_columns[k][rel] for k in UNIQUE_PLACED}, self.meta.features),
                "task_index": self._task_stats(task_index[e], length),
            }
            placed = {k: stats[k] for k in self.meta.features if k in stats}  # LeRobot's order: the features'

            chunk, file = self._data.place(length)
            self._data.write(table.slice(rel.start, length), self.schema)  # one row group per episode
            row = {
                "episode_index": first_episode + e,
                "tasks": [batch.tasks[e]],
                "length": length,
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": start,
                "dataset_to_index": start + length,
            }
            self._pending_rows.append(row)
            self._pending_stats.append(placed)
        self.finite &= all(np.isfinite(v).all() for v in batch.frames.values() if v.dtype.kind == "f")
        self.frames_written += int(batch.lengths.sum())
        for split in batch.splits:
            self.split_counts[split] += 1
        self.scene_index.extend(batch.scene_index)
        if len(self._pending_rows) >= FLUSH_EPISODES:
            self._flush()

    def _flush(self) -> None:
        """Write the pending episode-table rows and fold their statistics into the dataset's."""
        from lerobot.datasets.compute_stats import aggregate_stats

        if not self._pending_rows:
            return
        pending = self._pending_stats
        self._write_episode_rows(self._pending_rows, pending)
        self.stats = aggregate_stats(pending if self.stats is None else [self.stats, *pending])
        self._pending_rows, self._pending_stats = [], []

    def _check_split_order(self, splits: list[str]) -> None:
        last = max((i for i, s in enumerate(SPLITS) if self.split_counts[s]), default=0)
        order = [SPLITS.index(s) for s in splits]
        if order[0] < last or any(b < a for a, b in zip(order, order[1:], strict=False)):
            raise ValueError(f"episodes must arrive split by split {SPLITS}; got {splits[0]} after {SPLITS[last]}")

    def _table(self, batch: EpisodeBatch, first_episode: int, task_index: list[int]):
        """The batch's frames as one Arrow table in LeRobot's schema, placed after what is written, and the
        placed columns' values."""
        import pyarrow as pa

        total = int(batch.lengths.sum())
        placed = {
            "index": np.arange(self.frames_written, self.frames_written + total, dtype=np.int64),
            "episode_index": np.repeat(np.arange(first_episode, first_episode + len(batch.lengths)), batch.lengths),
            "task_index": np.repeat(np.asarray(task_index, dtype=np.int64), batch.lengths),
        }
        columns = [_arrow_column(placed.get(f.name, batch.frames[f.name]), f.type, total) for f in self.schema]
        return pa.Table.from_arrays(columns, schema=self.schema), placed

    def _task_stats(self, task_index: int, length: int) -> dict:
        """LeRobot's statistics of an episode's `task_index` column: a function of its value and length only, so
        taken once per pair (a dataset has a few tasks and lengths), not once per episode."""
        from lerobot.datasets.compute_stats import compute_episode_stats

        key = (task_index, length)
        if key not in self._task_stats_cache:
            column = {"task_index": np.full(length, task_index, dtype=np.int64)}
            self._task_stats_cache[key] = compute_episode_stats(column, self.meta.features)["task_index"]
        return self._task_stats_cache[key]

    def _write_episode_rows(self, rows: list[dict], stats: list[dict]) -> None:
        """The rows, each with its episode's statistics (the columns LeRobot's `flatten_dict({"stats": ...})`
        names), as LeRobot's metadata writer stores them (`pa.Table.from_pydict` of Python values: lists of
        doubles, of int64 for counts), built column by column."""
        import pyarrow as pa

        # Each row names the episodes file it lands in, as LeRobot's metadata writer records it.
        chunk, file = self._episodes.place(len(rows))
        columns = {key: pa.array([r[key] for r in rows]) for key in rows[0]}
        for key, by_stat in stats[0].items():
            for stat in by_stat:
                values = np.stack([e[key][stat] for e in stats]).reshape(len(stats), -1)
                flat = values.ravel().astype(np.int64 if values.dtype.kind in "iu" else np.float64)
                offsets = pa.array(np.arange(0, values.size + 1, values.shape[1], dtype=np.int32))
                columns[f"stats/{key}/{stat}"] = pa.ListArray.from_arrays(offsets, pa.array(flat))
        columns["meta/episodes/chunk_index"] = pa.array([chunk] * len(rows), pa.int64())
        columns["meta/episodes/file_index"] = pa.array([file] * len(rows), pa.int64())
        table = pa.table(columns)
        self._episodes.write(table, table.schema)

    def close(self) -> dict[str, str]:
        """Finish the files and write `info.json` (with the splits) and `stats.json`; returns the splits."""
        from lerobot.datasets.io_utils import write_info, write_stats

        if not self.episodes_written:
            raise ValueError("no episode was written: a dataset needs at least one")
        self._flush()
        self._data.close()
        self._episodes.close()
        splits = _split_ranges(self.split_counts)
        info = self.meta.info
        info.total_episodes, info.total_frames = self.episodes_written, self.frames_written
        info.total_tasks = len(self.meta.tasks)
        info.splits = splits
        write_info(info, self.root)
        write_stats(self.stats, self.root)
        self.splits = splits
        return splits


def _create_args(folder: Path, repo_id: str, fps: int, max_cuboids: int, max_cylinders: int) -> dict:
    """What LeRobot's `create` (of a dataset or of its metadata) is given for a dataset of the contract."""
    features_ = features(max_cuboids, max_cylinders)
    return {
        "repo_id": repo_id,
        "fps": fps,
        "features": features_,
        "root": folder,
        "robot_type": ROBOT_TYPE,
        "use_videos": False,
    }


def _split_ranges(counts: dict[str, int]) -> dict[str, str]:
    """LeRobot's `splits`: each non-empty split's episode range, the splits in `SPLITS` order."""
    splits, start = {}, 0
    for split in SPLITS:
        if counts.get(split):
            splits[split] = f"{start}:{start + counts[split]}"
        start += counts.get(split, 0)
    return splits


def _arrow_column(values: np.ndarray, arrow_type, n: int):
    """`values` (n, *shape) as an Arrow array of `arrow_type` (a fixed-size list, a `datasets` ArrayND extension
    over nested lists, or a scalar type)."""
    import pyarrow as pa

    if isinstance(arrow_type, pa.ExtensionType):
        storage = _arrow_column(values, arrow_type.storage_type, n)
        return pa.ExtensionArray.from_storage(arrow_type, storage)
    if pa.types.is_fixed_size_list(arrow_type) or pa.types.is_list(arrow_type):
        inner = values.reshape(n * values.shape[1], *values.shape[2:]) if values.ndim > 1 else values
        child = _arrow_column(np.ascontiguousarray(inner), arrow_type.value_type, len(inner))
        if pa.types.is_fixed_size_list(arrow_type):
            return pa.FixedSizeListArray.from_arrays(child, type=arrow_type)
        offsets = np.arange(0, (n + 1) * values.shape[1], values.shape[1], dtype=np.int32)
        return pa.ListArray.from_arrays(pa.array(offsets), child, type=arrow_type)
    return pa.array(values.reshape(n), type=arrow_type)


class _RollingParquet:
    """Parquet files of one kind (`template`), each written in row groups until LeRobot's size limit is reached,
    then the next file, as LeRobot's writers roll theirs (`update_chunk_file_indices`)."""

    def __init__(self, root: Path, template: str, chunks_size: int, size_in_mb: float, **parquet_options):
        self.root, self.template, self.chunks_size, self.size_in_mb = root, template, chunks_size, size_in_mb
        self.options = {"compression": "snappy", "use_dictionary": True, **parquet_options}
        self.chunk = self.file = 0
        self.writer = None
        self.rows = 0

    def place(self, rows: int) -> tuple[int, int]:
        """The (chunk, file) the next `rows` rows go to: the open file, unless they would take it past the size
        limit (judged from its average row size so far)."""
        from lerobot.datasets.utils import update_chunk_file_indices

        if self.writer is not None and self.rows:
            size_mb = self.path.stat().st_size / 1024**2
            if size_mb + size_mb / self.rows * rows >= self.size_in_mb:
                self.close()
                self.chunk, self.file = update_chunk_file_indices(self.chunk, self.file, self.chunks_size)
        return self.chunk, self.file

    @property
    def path(self) -> Path:
        return self.root / self.template.format(chunk_index=self.chunk, file_index=self.file)

    def write(self, table, schema) -> None:
        import pyarrow.parquet as pq

        if self.writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = pq.ParquetWriter(self.path, schema=schema, **self.options)
            self.rows = 0
        self.writer.write_table(table)
        self.rows += table.num_rows

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def write_by_add_frame(
    folder: Path, repo_id: str, episodes: list[Episode], fps: int, max_cuboids: int, max_cylinders: int
) -> dict[str, str]:
    """The same dataset through LeRobot's own recording path, frame by frame (`add_frame`, `save_episode`): the
    reference `DatasetStream` is checked against (tests) and timed against (benchmarks/bench_data_scale.py).
    Nothing in the library writes with it."""
    import datasets
    from lerobot.datasets.io_utils import write_info
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    datasets.disable_progress_bars()  # one "Map" bar per saved episode otherwise
    ds = LeRobotDataset.create(
        **_create_args(folder, repo_id, fps, max_cuboids, max_cylinders), data_files_size_in_mb=DATA_FILE_MB
    )
    ordered = [e for split in SPLITS for e in episodes if e.split == split]
    for ep in ordered:
        frames = episode_frames(ep, fps, max_cuboids, max_cylinders)
        for t in range(len(frames["index"])):
            ds.add_frame({**{k: np.array(frames[k][t]) for k in features(max_cuboids, max_cylinders)}, "task": ep.task})
        ds.save_episode()
    ds.finalize()
    splits = _split_ranges({split: sum(1 for e in ordered if e.split == split) for split in SPLITS})
    ds.meta.info.splits = splits
    write_info(ds.meta.info, ds.root)
    return splits
