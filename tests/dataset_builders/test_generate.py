import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from lerobot_avoid_everything.collision.fast import PlannerCollisionChecker
from lerobot_avoid_everything.data.generation import SHARDS, GenerationConfig, build
from lerobot_avoid_everything.geometry.transforms import pose_to_matrix
from lerobot_avoid_everything.robot import constants as C
from lerobot_avoid_everything.robot.kinematics import frame_pose

CONTRACT = {
    "observation.state": (7,),
    "observation.target": (7,),
    "observation.goal": (7,),
    "observation.scene.cuboids": (40, 10),
    "observation.scene.cylinders": (16, 9),
    "action": (7,),
}
FAST_EXPERT = {"time_limit": 0.3}
# The module's dataset (the `generated` fixture's)
GENERATED = {
    "family": "cubby",
    "num_scenes": 4,
    "problems_per_scene": 3,
    "seed": 0,
    "scenes_per_shard": 2,
    "split": (0.5, 0.25, 0.25),
    "expert": FAST_EXPERT,
}


def _episodes(ds):
    """Per episode: states (T, 7), actions, target, cuboids, cylinders, task."""
    out = []
    hf = ds.hf_dataset.with_format("numpy")
    idx = np.asarray(hf["episode_index"])
    for e in range(ds.num_episodes):
        rows = np.nonzero(idx == e)[0]
        first = ds[int(rows[0])]
        out.append(
            {
                "states": np.stack([np.asarray(v) for v in hf[rows]["observation.state"]]),
                "actions": np.stack([np.asarray(v) for v in hf[rows]["action"]]),
                "target": first["observation.target"].numpy(),
                "goals": np.stack([np.asarray(v) for v in hf[rows]["observation.goal"]]),
                "cuboids": first["observation.scene.cuboids"].numpy(),
                "cylinders": first["observation.scene.cylinders"].numpy(),
                "task": first["task"],
            }
        )
    return out


def test_every_episode_carries_the_rules_goal_and_ends_there(generated):
    """The dataset's goal feature is `task.choose_goal` of the episode's start, target and scene (recomputed
    here: no mismatch), constant over the episode, and the expert's trajectory ends exactly at it."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_avoid_everything.task import DEFAULT_GOAL_RULE, GOAL_RULES, choose_goal, observed_checker

    root, summary = generated
    ds = LeRobotDataset("local/test_cubby", root=root)
    assert summary["generation"]["goal_rule"] == DEFAULT_GOAL_RULE
    for ep in _episodes(ds):
        goal = ep["goals"][0]
        np.testing.assert_array_equal(ep["goals"], np.broadcast_to(goal, ep["goals"].shape))
        np.testing.assert_allclose(ep["states"][-1], goal, atol=1e-6)
        chosen = choose_goal(
            ep["target"].astype(np.float64),
            ep["states"][0].astype(np.float64),
            observed_checker(ep["cuboids"].astype(np.float64), ep["cylinders"].astype(np.float64)),
        )
        np.testing.assert_allclose(goal, chosen, atol=1e-5)
    assert GOAL_RULES[DEFAULT_GOAL_RULE] in (root / "README.md").read_text()  # the card says how it was chosen


def test_a_build_planned_to_the_nearest_goal_records_its_rule_and_keeps_it(generated, tmp_path):
    """`--goal-rule nearest`: every episode ends at the nearest admissible solution of its start, the metadata
    and the card name the rule, and the default rule's shards are never resumed into such a build."""
    import shutil

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dataset_builders.generate import main
    from lerobot_avoid_everything.task import GOAL_RULES, choose_goal, observed_checker

    root = tmp_path / "nearest"
    flags = ["--family", "cubby", "--num-scenes", "2", "--problems-per-scene", "3", "--time-limit", "0.3"]
    main(["--root", str(root), "--repo-id", "local/test_nearest", *flags, "--goal-rule", "nearest"])
    assert json.loads((root / "meta" / "avoid_everything.json").read_text())["generation"]["goal_rule"] == "nearest"
    assert GOAL_RULES["nearest"] in (root / "README.md").read_text()
    episodes = _episodes(LeRobotDataset("local/test_nearest", root=root))
    assert episodes
    for ep in episodes:
        start, target = ep["states"][0].astype(np.float64), ep["target"].astype(np.float64)
        checker = observed_checker(ep["cuboids"].astype(np.float64), ep["cylinders"].astype(np.float64))
        np.testing.assert_allclose(ep["goals"][0], choose_goal(target, start, checker, "nearest"), atol=1e-5)
        np.testing.assert_allclose(ep["states"][-1], ep["goals"][0], atol=1e-6)
    # The fixture's shards (the default rule), put where a build of the same scenes to nearest goals keeps its
    # own: the resume refuses them, naming the rule.
    other = tmp_path / "mixed"
    shutil.copytree(Path(f"{generated[0]}.shards"), Path(f"{other}.shards"))
    Path(f"{other}.shards", "generation.json").unlink()  # the folder's manifest: each shard's own record is read
    with pytest.raises(ValueError, match="made with other goal_rule;"):
        build(GenerationConfig(**GENERATED, goal_rule="nearest"), other, "local/test_mixed", workers=1, progress=False)
    with pytest.raises(ValueError, match="`goal_rule` must be one of"):
        GenerationConfig(goal_rule="any")


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen") / "cubby"
    summary = build(GenerationConfig(**GENERATED), root, "local/test_cubby", workers=1, progress=False)
    return root, summary


def test_dataset_holds_the_contract_and_valid_trajectories(generated):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, summary = generated
    ds = LeRobotDataset("local/test_cubby", root=root)
    for key, shape in CONTRACT.items():
        assert tuple(ds.meta.features[key]["shape"]) == shape
    assert ds.meta.features["observation.state"]["names"] == list(C.JOINT_NAMES)
    assert ds.num_episodes == summary["statistics"]["solved"] > 0
    dt = 1.0 / ds.fps
    for ep in _episodes(ds):
        q = ep["states"].astype(np.float64)
        assert ep["task"].startswith("cubby/")
        np.testing.assert_allclose(ep["actions"][:-1], ep["states"][1:])
        np.testing.assert_allclose(ep["actions"][-1], ep["states"][-1])
        checker = PlannerCollisionChecker(ep["cuboids"], ep["cylinders"], margin=0.005 - 1e-4)  # float32 storage
        assert checker.valid_batch(q).all()
        assert all(checker.motion_valid(q[k], q[k + 1], 0.01) for k in range(len(q) - 1))
        assert ((q >= C.JOINT_LIMITS_LOWER) & (q <= C.JOINT_LIMITS_UPPER)).all()
        assert (np.abs(np.diff(q, axis=0)) <= C.VELOCITY_LIMITS * dt * (1 + 1e-4)).all()
        T_end = frame_pose(torch.as_tensor(q[-1:]))[0].numpy()
        T_target = pose_to_matrix(torch.as_tensor(ep["target"], dtype=torch.float64)).numpy()
        assert np.linalg.norm(T_end[:3, 3] - T_target[:3, 3]) < 0.01
        cos = (np.trace(T_end[:3, :3].T @ T_target[:3, :3]) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 15.0


def test_split_by_scene_and_card(generated):
    root, summary = generated
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["splits"] == summary["splits"]
    scenes = summary["episode_scene_index"]
    ranges = {k: range(*map(int, v.split(":"))) for k, v in info["splits"].items()}
    by_split = {k: {scenes[i] for i in r} for k, r in ranges.items()}
    names = list(by_split)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not by_split[a] & by_split[b], "a scene appears in two splits"
    card = (root / "README.md").read_text()
    assert '"problems_per_scene": 3' in card and "solve rate" in card and "time_limit" in card


def _generate_cmd(root: Path, extra: list[str]) -> list[str]:
    return [
        sys.executable,
        "-m",
        "dataset_builders.generate",
        "--family",
        "tabletop",
        "--problems-per-scene",
        "2",
        "--time-limit",
        "0.3",
        "--scenes-per-shard",
        "1",
        "--root",
        str(root),
        "--repo-id",
        "local/t",
        *extra,
    ]


def test_kill_and_resume_loses_and_duplicates_nothing(tmp_path, killable):
    root = tmp_path / "tab"
    shards = tmp_path / "tab.shards"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    # Enough scenes that the kill lands mid-run however fast the expert is (a tabletop shard takes ~0.1 s).
    scenes = ["--num-scenes", "60"]
    proc = subprocess.Popen(_generate_cmd(root, scenes), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and len(list(shards.glob(SHARDS))) < 2:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in shards.glob(SHARDS)}
    assert 2 <= len(before) < 60, "the kill should land mid-run"
    # What a kill during `np.savez_compressed` leaves: a partial shard, dropped and redone on resume.
    (shards / "shard_00059.tmp.npz").write_bytes(b"PK\x03\x04 truncated")
    r = killable(_generate_cmd(root, scenes), env=env, timeout=600)
    assert r.returncode == 0, "\n".join(line for line in r.stderr.splitlines() if "episodes:" not in line)[-3000:]
    after = {p.name: p.stat().st_mtime_ns for p in shards.glob(SHARDS)}
    assert len(after) == 60
    assert all(after[name] == mtime for name, mtime in before.items()), "finished shards were redone"
    meta = json.loads((root / "meta" / "avoid_everything.json").read_text())
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/t", root=root)
    assert ds.num_episodes == meta["statistics"]["solved"] == len(meta["episode_scene_index"])
    counts = np.bincount(meta["episode_scene_index"])
    assert counts.max() <= 2  # at most problems-per-scene episodes per scene: nothing duplicated


def test_ray_on_two_local_cpus(tmp_path, killable):
    root = tmp_path / "ray"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    out = killable(_generate_cmd(root, ["--num-scenes", "2", "--ray", "--workers", "2"]), env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/t", root=root)
    assert ds.num_episodes >= 1
    assert len(list((tmp_path / "ray.shards").glob(SHARDS))) == 2


def test_planning_in_the_callers_process_gives_its_thread_count_back(tmp_path):
    """The planner runs on one thread; with `workers=1` that is the caller's process, whose later torch work (an
    evaluation, a training) must not stay on one thread."""
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        cfg = GenerationConfig(family="tabletop", num_scenes=1, problems_per_scene=1, expert=FAST_EXPERT)
        build(cfg, tmp_path / "d", "local/threads", workers=1, progress=False)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_bad_generation_parameters_are_named(tmp_path):
    with pytest.raises(ValueError, match="family"):
        GenerationConfig(family="kitchen")
    with pytest.raises(ValueError, match="split"):
        GenerationConfig(split=(0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="time_limit"):
        build(GenerationConfig(expert={"time_limit": 0}), tmp_path / "x", "local/x")


def test_the_same_command_and_seed_give_the_same_dataset_whatever_the_workers(tmp_path):
    # The planner's budget is a count of validity checks, not seconds: one worker or two, loaded or not, the
    # same trajectories come out (the 30 s cap is never what ends a 3,000-check planning).
    from lerobot_avoid_everything.data.frames import read_frames

    cfg = GenerationConfig(
        family="tabletop",
        num_scenes=4,
        problems_per_scene=2,
        seed=11,
        scenes_per_shard=1,
        expert={"check_budget": 3000, "time_limit": 30.0},
    )
    runs = []
    for workers in (1, 2):
        summary = build(cfg, tmp_path / f"w{workers}", "local/det", workers=workers, progress=False)
        assert summary["statistics"]["time_capped_problems"] == 0
        runs.append(read_frames(tmp_path / f"w{workers}"))
    assert len(runs[0]["action"]) > 0
    for key in ("observation.state", "action", "observation.target", "episode_index"):
        np.testing.assert_array_equal(runs[0][key], runs[1][key], err_msg=key)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_two_node_ray_cluster_builds_the_local_dataset_and_resumes(tmp_path, killable):
    """A real cluster on this machine: a head with no CPU (it plans nothing) and a worker node with two. Tasks get
    no path, so every shard reaches the driver through the object store; the dataset equals the local build of
    the same command, and a rerun after losing a shard plans only that one."""
    from lerobot_avoid_everything.data.frames import read_frames

    ray = str(Path(sys.executable).with_name("ray"))
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    port = _free_port()
    address = f"127.0.0.1:{port}"
    common = ["--node-ip-address=127.0.0.1", "--disable-usage-stats"]
    head = [ray, "start", "--head", f"--port={port}", "--num-cpus=0", "--include-dashboard=false", *common]
    worker = [ray, "start", f"--address={address}", "--num-cpus=2", *common]
    scenes = ["--num-scenes", "4", "--seed", "21", "--check-budget", "3000", "--time-limit", "30"]
    log = tmp_path / "ray_start.log"
    try:
        for cmd in (head, worker):
            # Not `killable`: the node's daemons must outlive `ray start` (they are in its process group), and a
            # log file, not a pipe, takes their output.
            with open(log, "a") as out:
                r = subprocess.run(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, timeout=180)
            assert r.returncode == 0, log.read_text()[-2000:]
        cluster = tmp_path / "cluster"
        r = killable(_generate_cmd(cluster, [*scenes, "--ray", "--ray-address", address]), env=env, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        summary = json.loads((cluster / "meta" / "avoid_everything.json").read_text())
        assert list(summary["ray_shards_by_node"].values()) == [4]  # all on the worker node: the head has no CPU
        shards = tmp_path / "cluster.shards"
        lost = shards / "shard_00002.npz"
        lost.unlink()
        kept = {p.name: p.stat().st_mtime_ns for p in shards.glob(SHARDS)}
        r = killable(_generate_cmd(cluster, [*scenes, "--ray", "--ray-address", address]), env=env, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        assert lost.exists() and all((shards / name).stat().st_mtime_ns == mtime for name, mtime in kept.items()), (
            "finished shards were planned again"
        )
    finally:
        killable([ray, "stop", "--force"], env=env, timeout=120)
    local = tmp_path / "local"
    r = killable(_generate_cmd(local, scenes), env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    a, b = read_frames(cluster), read_frames(local)
    assert len(a["action"]) > 0
    for key in ("observation.state", "action", "observation.goal", "observation.scene.cuboids", "episode_index"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
