"""The drills of issue 35 for `bench_faults.py`: paths, reinstalls, outputs and resources, finished work, one-line
failures, each a real command (or a library call) on a source tree, judged as in `_input_drills`.

A drill that kills a run does so from inside it, at a chosen file operation (`os._exit`, as `kill -9`: no
`finally`, no `atexit`), so the instant is the same on every tree and every machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _input_drills import Outcome, _env, _module, _py, _run, _user_lines, judge_cli

_GEN = "dataset_builders.generate"
_EVAL = "lerobot_avoid_everything.evaluation"
_TINY = ["--family", "tabletop", "--num-scenes", "1", "--problems-per-scene", "1", "--seed", "4"]

# Dies just before the install puts the new write's first file in place (on the former code, once the old files
# are moved aside; now, at the swap): a rerun stopped mid-install, at the same point of either tree.
_KILLED_RERUN = """
import os, sys
from lerobot_avoid_everything.data import writer as W
def dying(fn):
    def call(src, dst, *a, **k):
        if ".partial/dataset" in str(src):
            os._exit(137)
        return fn(src, dst, *a, **k)
    return call
install = W._install
def install_dying(*a, **k):
    os.replace, os.rename = dying(os.replace), dying(os.rename)
    if hasattr(W, "_exchange"):
        W._exchange = dying(W._exchange)
    return install(*a, **k)
W._install = install_dying
from dataset_builders.generate import main
main(sys.argv[1:])
"""


def killed_rerun(tree: Path, fx: dict, work: Path) -> Outcome:
    root = work / "ds"
    args = [*_TINY, "--root", str(root)]
    if _module(tree, _GEN, args).returncode:
        return Outcome("unclear", "the first run failed")
    (root / "notes.txt").write_text("mine")
    killed = _run(tree, [sys.executable, "-c", _KILLED_RERUN, *args])
    state = _loads(tree, root)
    again = _module(tree, _GEN, args)
    notes = (root / "notes.txt").exists()
    said = f"killed (exit {killed.returncode}); root then {state}; same command again: exit {again.returncode}"
    if again.returncode or not notes:
        tail = (_user_lines(again.stderr) or [""])[-1][:90]
        return Outcome("lost", f"{said}: {tail}" + ("" if notes else "; notes.txt gone"))
    return Outcome("kept" if state == "loadable" else "unclear", said + "; notes.txt kept")


def _loads(tree: Path, root: Path) -> str:
    code = (
        f"from lerobot.datasets.lerobot_dataset import LeRobotDataset\nLeRobotDataset('local/x', root={str(root)!r})\n"
    )
    return "loadable" if _run(tree, [sys.executable, "-c", code]).returncode == 0 else "not loadable"


def converter_into_its_input_folder(tree: Path, fx: dict, work: Path) -> Outcome:
    ref = work / "cubby_train.hdf5"
    ref.write_bytes(fx["ref"].read_bytes())
    r = _module(tree, "dataset_builders.convert_reference", [str(ref), "--root", str(work), "--overwrite"])
    if not ref.exists():
        return Outcome("lost", f"exit {r.returncode}; the input cubby_train.hdf5 deleted")
    return judge_cli(r, "contains the input")


def evaluation_into_a_file(tree: Path, fx: dict, work: Path) -> Outcome:
    out = work / "results"
    out.write_text("")
    t0 = time.monotonic()
    r = _module(
        tree, _EVAL, ["--methods", "expert", "--num-problems", "2", "--family", "tabletop", "--output-dir", str(out)]
    )
    o = judge_cli(r, "--output-dir")
    if o.verdict != "clear" and r.returncode:
        return Outcome("lost", f"exit {r.returncode} after {time.monotonic() - t0:.0f} s of the expert: nothing saved")
    return o


def _unreachable_dataset(fx: dict, work: Path) -> Path:
    """A copy of the fixture dataset whose second episode's target is 3 m away."""
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    root = work / "far"
    shutil.copytree(fx["data"], root)
    for path in (root / "data").rglob("*.parquet"):
        t = pq.read_table(path)
        target = np.stack(t.column("observation.target").to_numpy(zero_copy_only=False))
        target[np.asarray(t.column("episode_index")) == 1, :3] = [3.0, 0.0, 0.5]
        col = pa.array(list(target.astype(np.float32)), type=t.schema.field("observation.target").type)
        pq.write_table(t.set_column(t.schema.get_field_index("observation.target"), "observation.target", col), path)
    info = json.loads((root / "meta" / "info.json").read_text())
    info["splits"] = {"train": f"0:{info['total_episodes']}"}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    return root


def evaluation_with_an_unreachable_problem(tree: Path, fx: dict, work: Path) -> Outcome:
    root = _unreachable_dataset(fx, work)
    out = work / "eval"
    args = ["--methods", "expert", "--dataset-root", str(root), "--split", "train", "--output-dir", str(out)]
    r = _module(tree, _EVAL, args)
    if r.returncode:
        return Outcome("lost", f"exit {r.returncode}: {(_user_lines(r.stderr) or ['?'])[-1][:100]}; nothing saved")
    kept = json.loads((out / "results.json").read_text())
    skipped = kept.get("skipped_problems")
    if not skipped:
        return Outcome("silent", "exit 0; the problem without a goal is not named")
    return Outcome("kept", f"exit 0; {len(skipped)} problem left out and named: {skipped[0]['reason'][:80]}")


def reach_log_into_a_folder(tree: Path, fx: dict, work: Path) -> Outcome:
    args = [f"--policy_path={fx['checkpoint']}", "--dry_run=true", "--timeout_s=2", f"--log_file={work}"]
    r = _module(tree, "lerobot_avoid_everything.real.reach", args)
    if r.returncode != 2 and not any(work.iterdir()):
        return Outcome("lost", f"ran, then exit {r.returncode}: no log, no summary")
    return judge_cli(r, "--log_file")


_HOLD = """
import sys, time
from lerobot_avoid_everything.data.writer import root_lock
with root_lock(sys.argv[1], "holder"):
    print("held", flush=True)
    time.sleep(600)
"""


def symlinked_root_in_use(tree: Path, fx: dict, work: Path) -> Outcome:
    real = work / "ds"
    (work / "link").symlink_to(real, target_is_directory=True)
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(real)], cwd=tree, env=_env(tree), stdout=subprocess.PIPE, text=True
    )
    try:
        holder.stdout.readline()
        r = _module(tree, _GEN, [*_TINY, "--root", str(work / "link")])
    finally:
        holder.kill()
        holder.wait()
    if r.returncode == 0:
        return Outcome("silent", "exit 0: wrote the dataset another run holds")
    return judge_cli(r, "another run")


def empty_root(tree: Path, fx: dict, work: Path) -> Outcome:
    cmd = [sys.executable, "-m", _GEN, *_TINY, "--root", ""]
    r = subprocess.run(cmd, cwd=work, env=_env(tree), capture_output=True, text=True, timeout=600)
    if r.returncode == 0:
        return Outcome("silent", f"exit 0; wrote {len(list(work.iterdir()))} entries into the current folder")
    return judge_cli(r, "--root")


def bad_repo_id(tree: Path, fx: dict, work: Path) -> Outcome:
    r = _module(tree, _GEN, [*_TINY, "--root", str(work / "ds"), "--repo-id", "me/bad id!"])
    if r.returncode == 0:
        card = (work / "ds" / "README.md").read_text() if (work / "ds" / "README.md").exists() else ""
        return Outcome("silent", "exit 0" + ("; the card says repo me/bad id!" if "bad id!" in card else ""))
    return judge_cli(r, "--repo-id")


def converter_same_file_twice(tree: Path, fx: dict, work: Path) -> Outcome:
    r = _module(tree, "dataset_builders.convert_reference", [str(fx["ref"]), str(fx["ref"]), "--root", str(work / "o")])
    if r.returncode == 0:
        return Outcome("silent", "exit 0: " + (r.stdout.strip().splitlines() or ["?"])[-1][:100])
    return judge_cli(r, "twice")


def two_evaluations_one_folder(tree: Path, fx: dict, work: Path) -> Outcome:
    out = work / "eval"
    cmd = [sys.executable, "-m", _EVAL, "--methods", "expert", "--family", "tabletop", "--output-dir", str(out)]
    first = subprocess.Popen(
        [*cmd, "--num-problems", "40"],
        cwd=tree,
        env=_env(tree),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    for line in first.stdout:  # the first one has started its methods ("evaluating ...")
        if line.startswith("evaluating"):
            break
    second = _run(tree, [*cmd, "--num-problems", "1", "--seed", "9"])
    first.communicate(timeout=600)
    if first.returncode == 0 and second.returncode == 0:
        return Outcome("silent", "both exit 0; results.json holds only the last one's")
    return judge_cli(second, "another run")


def family_beside_dataset(tree: Path, fx: dict, work: Path) -> Outcome:
    args = ["--methods", "expert", "--dataset-root", str(fx["data"]), "--split", "train", "--family", "dresser"]
    r = _module(tree, _EVAL, [*args, "--num-problems", "1", "--output-dir", str(work / "e")])
    if r.returncode == 0:
        return Outcome("silent", "exit 0; --family ignored, yet recorded in the results")
    return judge_cli(r, "--family")


def stray_parquet(tree: Path, fx: dict, work: Path) -> Outcome:
    root = work / "ds"
    args = [*_TINY, "--root", str(root)]
    _module(tree, _GEN, args)
    data = next((root / "data").rglob("file-*.parquet"))
    stray = data.with_name("extra.parquet")
    stray.write_bytes(data.read_bytes())
    r = _module(tree, _GEN, args)
    if not stray.exists():
        return Outcome("lost", f"exit {r.returncode}; extra.parquet deleted")
    warned = [line for line in r.stderr.splitlines() if "extra.parquet" in line]
    if r.returncode == 0 and not warned:
        return Outcome("silent", "exit 0; extra.parquet kept, LeRobot reads its frames too, nothing said")
    return Outcome("clear" if warned else "unclear", (warned or ["?"])[0][-160:])


def lock_is_a_folder(tree: Path, fx: dict, work: Path) -> Outcome:
    (work / ".ds.lock").mkdir()
    return judge_cli(_module(tree, _GEN, [*_TINY, "--root", str(work / "ds")]), ".ds.lock")


def empty_shard(tree: Path, fx: dict, work: Path) -> Outcome:
    shards = work / "ds.shards"
    shards.mkdir()
    (shards / "shard_00000.npz").write_bytes(b"")
    return judge_cli(_module(tree, _GEN, [*_TINY, "--root", str(work / "ds")]), "shard_00000.npz")


def corrupt_manifest(tree: Path, fx: dict, work: Path) -> Outcome:
    shards = work / "ds.shards"
    shards.mkdir()
    (shards / "generation.json").write_text("{ not json")
    return judge_cli(_module(tree, _GEN, [*_TINY, "--root", str(work / "ds")]), "generation.json")


def hdf5_group(tree: Path, fx: dict, work: Path) -> Outcome:
    import h5py

    path = work / "group.hdf5"
    path.write_bytes(fx["ref"].read_bytes())
    with h5py.File(path, "r+") as f:
        del f["cuboid_dims"]
        f.create_group("cuboid_dims")
    r = _module(tree, "dataset_builders.convert_reference", [str(path), "--root", str(work / "o")])
    return judge_cli(r, "'cuboid_dims'")


def _timed_eval(tree: Path, work: Path, args: list[str], expected: str, env: dict | None = None) -> Outcome:
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", _EVAL, *args, "--output-dir", str(work / "e")]
    r = subprocess.run(cmd, cwd=tree, env={**_env(tree), **(env or {})}, capture_output=True, text=True, timeout=900)
    o = judge_cli(r, expected)
    if o.verdict != "clear":
        o.said += f" (after {time.monotonic() - t0:.0f} s)"
    return o


def cuda_without_gpu(tree: Path, fx: dict, work: Path) -> Outcome:
    args = ["--methods", "expert", "policy", "--policy-path", str(fx["checkpoint"]), "--num-problems", "2"]
    return _timed_eval(tree, work, [*args, "--family", "tabletop", "--device", "cuda"], "--device")


def glx_without_display(tree: Path, fx: dict, work: Path) -> Outcome:
    args = ["--methods", "octomap_rrtconnect", "--obs-type", "depth", "--num-problems", "1", "--family", "tabletop"]
    return _timed_eval(tree, work, args, "MUJOCO_GL=glx", {"MUJOCO_GL": "glx", "DISPLAY": ""})


def infinite_rate(tree: Path, fx: dict, work: Path) -> Outcome:
    args = [f"--policy_path={fx['checkpoint']}", "--dry_run=true", "--rate_hz=inf", "--timeout_s=2"]
    return judge_cli(_module(tree, "lerobot_avoid_everything.real.reach", args), "--rate_hz")


def offline_push(tree: Path, fx: dict, work: Path) -> Outcome:
    r = _module(tree, _GEN, [*_TINY, "--root", str(work / "ds"), "--repo-id", "me/ds", "--push-to-hub"])
    o = judge_cli(r, "HF_HUB_OFFLINE")
    if o.verdict != "clear" and (work / "ds" / "meta" / "info.json").exists():
        o.said += " (after the dataset was written)"
    return o


def py_drill(code: str, expected: str) -> Callable:
    return lambda tree, fx, work: _py(tree, code, expected)


def drills() -> list[tuple[str, str, Callable]]:
    """(group, what the user did, drill): issue 35's."""
    from _input_drills import _policy_code

    return [
        ("work lost", "a rerun killed in its install, then the same command", killed_rerun),
        ("work lost", "`convert_reference X/cubby_train.hdf5 --root X --overwrite`", converter_into_its_input_folder),
        ("work lost", "`evaluation --output-dir` an existing file", evaluation_into_a_file),
        ("work lost", "`evaluation` of a split holding a target out of reach", evaluation_with_an_unreachable_problem),
        ("work lost", "`reach --log_file` a folder", reach_log_into_a_folder),
        ("silent", "`--root` a symlink to a root another run is writing", symlinked_root_in_use),
        ("silent", "`generate --root ''`", empty_root),
        ("silent", "`generate --repo-id 'me/bad id!'`", bad_repo_id),
        ("silent", "converter given the same file twice", converter_same_file_twice),
        ("silent", "two evaluations into one `--output-dir` at once", two_evaluations_one_folder),
        ("silent", "`evaluation --family` beside `--dataset-root`", family_beside_dataset),
        ("silent", "a stray parquet file under `data/`, then a rerun", stray_parquet),
        ("unreadable", "the root's lock path is a folder", lock_is_a_folder),
        ("unreadable", "an empty shard file", empty_shard),
        ("unreadable", "a corrupt `generation.json`", corrupt_manifest),
        ("unreadable", "converter: an HDF5 group where an array belongs", hdf5_group),
        ("unreadable", "`evaluation --device cuda` without a GPU, expert first", cuda_without_gpu),
        ("unreadable", "`MUJOCO_GL=glx` without a display (depth)", glx_without_display),
        ("unreadable", "`reach --rate_hz=inf`", infinite_rate),
        ("unreadable", "`generate --push-to-hub` offline", offline_push),
        (
            "unreadable",
            "policy batch of 0 rows",
            py_drill(
                _policy_code("batch = {k: v[:0] for k, v in batch.items()}"),
                "holds 0 rows",
            ),
        ),
        (
            "unreadable",
            "policy state of bools",
            py_drill(_policy_code("batch['observation.state'] = batch['observation.state'] > 0"), "floating-point"),
        ),
    ]
