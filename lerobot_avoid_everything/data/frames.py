"""A LeRobotDataset's frames as numpy arrays, read straight from its parquet files with pyarrow.

For tools that need every frame at once (evaluation problem sets, learning benchmarks, tests) without a
DataLoader. pandas is avoided on purpose: once `datasets` (hence LeRobot) is imported, pandas turns the
`(K, 10)` scene columns into `datasets`' extension dtype, which breaks filtering and concatenation
(`'PandasArrayExtensionDtype' object has no attribute 'v'`). Extension columns are read as their storage.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _to_numpy(column) -> np.ndarray:
    import pyarrow as pa

    arr, shape = column, []
    if isinstance(arr.type, pa.ExtensionType):
        arr = arr.storage
    while pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type) or pa.types.is_fixed_size_list(arr.type):
        lengths = arr.value_lengths().to_numpy(zero_copy_only=False)
        if len(lengths) and (lengths != lengths[0]).any():
            raise ValueError(f"ragged list column of type {column.type}: lengths {sorted(set(lengths.tolist()))[:5]}")
        shape.append(int(lengths[0]) if len(lengths) else 0)
        arr = arr.flatten()
    return arr.to_numpy(zero_copy_only=False).reshape(len(column), *shape)


def read_frames(root: str | Path, columns: list[str] | None = None) -> dict[str, np.ndarray]:
    """Every frame of the dataset at `root`, column by column: `{key: (num_frames, *shape)}`, in file order."""
    import pyarrow as pa

    files = sorted((Path(root) / "data").rglob("*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}: no parquet files under data/ (not a LeRobotDataset root?)")
    table = pa.concat_tables([_read_table(f, columns) for f in files])
    return {name: _to_numpy(table[name].combine_chunks()) for name in table.column_names}


def _read_table(path: Path, columns: list[str] | None = None):
    """One data file; a truncated or corrupt one named (`CorruptFileError`), not a pyarrow traceback."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from lerobot_avoid_everything._resources import CorruptFileError

    try:
        return pq.read_table(path, columns=columns)
    except (pa.ArrowException, OSError) as exc:
        raise CorruptFileError(
            f"{path} is not a readable parquet file ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})"
        ) from None


def check_finite(frames: dict[str, np.ndarray], root: str | Path) -> None:
    """`ValueError` naming the key, episode and frame of the first frame (in file order) holding a non-finite
    value in a float column."""
    first = {}
    for key, values in frames.items():
        if np.issubdtype(values.dtype, np.floating):
            bad = np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1))
            if len(bad):
                first[key] = (int(bad[0]), len(bad))
    if first:
        key = min(first, key=lambda k: first[k][0])
        i, count = first[key]
        where = f"episode {int(frames['episode_index'][i])}, frame {int(frames['frame_index'][i])}"
        raise ValueError(f"dataset {root}: `{key}` is not finite at {where} ({count} frames of it in all)")


def check_all_finite(root: str | Path) -> None:
    """`check_finite` over every frame of every data file of the dataset at `root`, one file at a time (a
    dataset larger than memory is read in pieces): the first non-finite value is named with its key, episode and
    frame, wherever the statistics hide it (a NaN in one frame need not show in min, max or mean).

    A file this project's writer wrote with finite values and that is unchanged since (the size and mtime its
    marker recorded) is not read again: the writer checked it."""
    import json

    from lerobot_avoid_everything.data.writer import MARKER

    root = Path(root)
    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}: no parquet files under data/ (not a LeRobotDataset root?)")
    marker = root / "meta" / MARKER
    written = json.loads(marker.read_text()) if marker.is_file() else {}
    known = written.get("files", {}) if written.get("frames_finite") else {}
    for path in files:
        st = path.stat()
        if known.get(path.relative_to(root).as_posix()) == [st.st_size, st.st_mtime_ns]:
            continue
        table = _read_table(path)
        frames = {name: _to_numpy(table[name].combine_chunks()) for name in table.column_names}
        check_finite(frames, root)
