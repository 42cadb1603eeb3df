"""The dataset stream (`data/stream.py`) writes what LeRobot's own `add_frame` path writes, and the build that
streams through it holds one shard at a time."""

import json
import tracemalloc

import numpy as np
import pyarrow.parquet as pq
import pytest

from lerobot_avoid_everything.data.generation import SHARDS, GenerationConfig, _episodes, build
from lerobot_avoid_everything.data.stream import (
    SPLITS,
    DatasetStream,
    Episode,
    prepare,
    stack_stats,
    unstack_stats,
    write_by_add_frame,
)

FAST_EXPERT = {"time_limit": 0.3}


def _fingerprintless(schema):
    """The data file's schema without the `fingerprint` `datasets` stamps on it (a hash of the first episode's
    in-memory `Dataset` object, different for every run of the same write)."""
    meta = json.loads(schema.metadata[b"huggingface"])
    meta.pop("fingerprint", None)
    return schema.with_metadata({b"huggingface": json.dumps(meta).encode()})


def _assert_same_dataset(a, b):
    """Every file LeRobot reads: the frames column by column, the episode table, the tasks, `info.json` exactly,
    `stats.json` within float tolerance."""
    files = sorted(p.relative_to(a).as_posix() for p in a.rglob("*.parquet"))
    assert files == sorted(p.relative_to(b).as_posix() for p in b.rglob("*.parquet"))
    for rel in files:
        ta, tb = pq.read_table(a / rel), pq.read_table(b / rel)
        assert _fingerprintless(ta.schema) == _fingerprintless(tb.schema) if rel.startswith("data/") else True
        assert ta.column_names == tb.column_names, rel
        assert ta.num_rows == tb.num_rows, rel
        for name in ta.column_names:
            va, vb = ta[name].to_pylist(), tb[name].to_pylist()
            if name.startswith("stats/"):  # float64 statistics, folded in another order
                np.testing.assert_allclose(np.array(va, float), np.array(vb, float), rtol=1e-6, atol=1e-9, err_msg=name)
            else:
                assert va == vb, f"{rel}: column {name}"
    assert json.loads((a / "meta/info.json").read_text()) == json.loads((b / "meta/info.json").read_text())
    sa, sb = (json.loads((d / "meta/stats.json").read_text()) for d in (a, b))
    assert sa.keys() == sb.keys()
    for key in sa:
        assert sa[key].keys() == sb[key].keys()
        for stat in sa[key]:
            np.testing.assert_allclose(sa[key][stat], sb[key][stat], rtol=1e-6, atol=1e-9, err_msg=f"{key}/{stat}")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A small mixed build (three splits, two families, several shards) and its shards' episodes."""
    root = tmp_path_factory.mktemp("stream") / "mixed"
    cfg = GenerationConfig(
        family="tabletop,cubby",
        num_scenes=8,
        problems_per_scene=2,
        seed=5,  # 4 train scenes, 1 val, 3 test
        scenes_per_shard=2,
        split=(0.5, 0.25, 0.25),
        expert=FAST_EXPERT,
    )
    summary = build(cfg, root, "local/stream", progress=False)
    episodes = []
    for path in sorted(root.with_name("mixed.shards").glob(SHARDS)):
        with np.load(path) as data:
            episodes += [
                Episode(**{**vars(e), **{k: np.array(v) for k, v in vars(e).items() if isinstance(v, np.ndarray)}})
                for e in _episodes(cfg, json.loads(str(data["records"])), data)
            ]
    return root, summary, episodes


def test_the_build_writes_what_lerobots_add_frame_path_writes(built, tmp_path):
    root, summary, episodes = built
    assert {e.split for e in episodes} == set(SPLITS), "the build should exercise all three splits"
    assert len({e.task for e in episodes}) >= 3
    splits = write_by_add_frame(tmp_path / "reference", "local/stream", episodes, 18, 40, 16)
    assert splits == summary["splits"]
    _assert_same_dataset(root, tmp_path / "reference")


def test_lerobot_reads_the_streamed_dataset(built):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, summary, episodes = built
    ds = LeRobotDataset("local/stream", root=root)
    assert ds.num_episodes == len(episodes) == summary["statistics"]["solved"]
    assert ds.meta.info.splits == summary["splits"]
    last = ds[len(ds) - 1]
    np.testing.assert_allclose(last["observation.state"].numpy(), episodes[-1].trajectory[-1], atol=0)
    assert last["task"] == episodes[-1].task and int(last["episode_index"]) == len(episodes) - 1


def test_files_roll_over_at_the_size_limit_and_each_episode_names_its_file(built, tmp_path):
    """With LeRobot's file size set tiny, the same episodes spread over many data and episode files (several
    batches of them), LeRobot reads them back unchanged, and each episode's row names the file holding its
    frames."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.data.frames import read_frames

    root, _, episodes = built
    ordered = [e for s in SPLITS for e in episodes if e.split == s]
    stream = DatasetStream(tmp_path / "small", "local/stream", 18, 40, 16, data_files_size_in_mb=0.02)
    for k in range(0, len(ordered), 5):
        stream.append(prepare(ordered[k : k + 5], 18, 40, 16))
    stream.close()
    data_files = sorted((tmp_path / "small" / "data").rglob("*.parquet"))
    assert len(data_files) >= 3
    a, b = read_frames(root), read_frames(tmp_path / "small")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    ds = LeRobotDataset("local/stream", root=tmp_path / "small")
    assert ds.num_episodes == len(ordered)
    for row in ds.meta.episodes:
        path = (
            tmp_path
            / "small"
            / ds.meta.data_path.format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"])
        )
        held = set(pq.read_table(path, columns=["episode_index"])["episode_index"].to_pylist())
        assert row["episode_index"] in held


def test_episode_statistics_survive_the_shard_file():
    rng = np.random.default_rng(0)
    eps = [Episode(rng.normal(size=(5, 7)), rng.normal(size=7), rng.normal(size=(2, 10)), np.zeros((0, 9)), "t/x")]
    eps.append(Episode(rng.normal(size=(3, 7)), rng.normal(size=7), rng.normal(size=(1, 10)), np.zeros((0, 9)), "t/y"))
    stats = prepare(eps, 18, 4, 2).stats
    again = unstack_stats(stack_stats(stats))
    assert [e.keys() for e in again] == [e.keys() for e in stats]
    for a, b in zip(stats, again, strict=True):
        for key in a:
            for stat in a[key]:
                np.testing.assert_array_equal(a[key][stat], b[key][stat])


def test_bad_batches_are_refused_by_name(tmp_path):
    rng = np.random.default_rng(0)

    def ep(split, frames=4):
        return Episode(
            rng.normal(size=(frames, 7)), rng.normal(size=7), np.zeros((1, 10)), np.zeros((0, 9)), "t/x", split
        )

    stream = DatasetStream(tmp_path / "d", "local/x", 18, 4, 2)
    stream.append(prepare([ep("train"), ep("val")], 18, 4, 2))
    with pytest.raises(ValueError, match="split by split"):
        stream.append(prepare([ep("train")], 18, 4, 2))
    with pytest.raises(ValueError, match="T >= 2"):
        prepare([ep("val", frames=1)], 18, 4, 2)
    with pytest.raises(ValueError, match="raise --max-cuboids"):
        prepare([ep("val")], 18, 0, 2)
    with pytest.raises(ValueError, match="no episode"):
        DatasetStream(tmp_path / "e", "local/x", 18, 4, 2).close()


def _traced_peak_of_writing(cfg, root) -> int:
    """Peak Python-traced memory of a build whose shards are all planned already: what the driver holds to write
    them."""
    tracemalloc.start()
    try:
        build(cfg, root, "local/mem", progress=False, overwrite=True)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_build_of_four_times_the_episodes_does_not_hold_four_times_the_memory(tmp_path, monkeypatch):
    """The driver writes as shards come: building 4x the scenes (planned beforehand, so only the writing is
    traced) peaks at nearly the same memory. Holding every episode, as the former build did, peaks ~4x. The
    driver's buffers (episodes gathered into one write, episode-table rows) hold 256 episodes each: set here to
    one shard of one scene and to 2 rows, so that a build small enough for a test is many times their size."""
    from lerobot_avoid_everything.data import generation, stream

    monkeypatch.setattr(generation, "WRITE_BATCH", 1)
    monkeypatch.setattr(stream, "FLUSH_EPISODES", 2)
    peaks = {}
    for scenes in (12, 48):
        cfg = GenerationConfig(
            family="tabletop", num_scenes=scenes, problems_per_scene=2, seed=5, scenes_per_shard=1, expert=FAST_EXPERT
        )
        root = tmp_path / f"s{scenes}"
        summary = build(cfg, root, "local/mem", workers=2, progress=False)
        assert summary["statistics"]["solved"] >= scenes
        peaks[scenes] = _traced_peak_of_writing(cfg, root)
    assert peaks[48] <= 1.25 * peaks[12], peaks
