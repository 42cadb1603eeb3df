"""Fault drills: what a crash, a second run, a burst of commands and a bad joint reading do, measured.

    python benchmarks/bench_faults.py --before c9c4152   # writes the "faults" section of benchmarks/RESULTS.md
    python benchmarks/bench_faults.py --before c9c4152 --inputs-only   # the bad-input drills alone

- the bad-input drills of `_input_drills.py` (a user's mistakes at every CLI and library entry point), run on
  this tree and on the `--before` commit checked out as a git worktree: lost / silent / unclear / clear;

- kill -9 mid-generation, then the same command again: episodes lost and duplicated against an uninterrupted run
  of the same command (the dataset's frames compared);
- two generate runs on one root at once: what the second does, and whether the first finishes intact;
- a burst of `StepLimiter` calls for 150 ms toward a far target: the peak joint speed commanded, against the
  velocity bound (the fastest joint's mean speed), with the time-based limiter and with the old per-call one (each call a full tick) beside it;
- a NaN joint reading at a hold's reset: what is sent afterwards.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import ROOT, machine, write_section  # noqa: E402

from lerobot_avoid_everything.data.frames import read_frames  # noqa: E402
from lerobot_avoid_everything.real.safety import StepLimiter, StepLimits, UnsafeCommandError, limit_step  # noqa: E402
from lerobot_avoid_everything.robot import constants as C  # noqa: E402

ARGS = ["--family", "tabletop", "--num-scenes", "8", "--problems-per-scene", "2", "--scenes-per-shard", "1"]


def _generate(root: Path, wait: bool = True):
    cmd = [sys.executable, "-m", "dataset_builders.generate", "--root", str(root), "--repo-id", "local/f", *ARGS]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    if wait:
        return subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    return subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _episodes(root: Path) -> set[bytes]:
    f = read_frames(root)
    return {
        f["action"][f["episode_index"] == e].tobytes() for e in np.unique(f["episode_index"])
    }  # an episode by its content


def kill_drill(tmp: Path) -> str:
    assert _generate(tmp / "clean").returncode == 0
    proc = _generate(tmp / "killed", wait=False)
    shards = tmp / "killed.shards"
    while len(list(shards.glob("shard_*.npz"))) < 3 and proc.poll() is None:
        time.sleep(0.05)
    done_at_kill = len(list(shards.glob("shard_*.npz")))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert _generate(tmp / "killed").returncode == 0
    clean, resumed = _episodes(tmp / "clean"), _episodes(tmp / "killed")
    f = read_frames(tmp / "killed")
    count = len(np.unique(f["episode_index"]))
    return (
        f"| kill -9 after {done_at_kill} of 8 shards, same command again | {len(clean)} episodes uninterrupted,"
        f" {count} after the resume | lost {len(clean - resumed)}, duplicated {count - len(resumed)},"
        f" different {len(resumed ^ clean)} |"
    )


def concurrent_drill(tmp: Path) -> str:
    first = _generate(tmp / "shared", wait=False)
    lock = tmp / ".shared.lock"
    while not (lock.exists() and lock.read_text().strip()) and first.poll() is None:
        time.sleep(0.05)
    second = _generate(tmp / "shared")
    first.wait()
    said = (second.stderr.strip().splitlines() or ["(nothing)"])[-1]
    ok = first.returncode == 0 and (tmp / "shared" / "meta" / "info.json").exists()
    return (
        f"| a second generate on the same root while the first runs | second: exit {second.returncode},"
        f" `{said[:110]}` | first finished intact: {ok} |"
    )


def burst_drill() -> tuple[str, str]:
    limits = StepLimits(dt=0.04, speed_fraction=0.5)
    target = C.clamp_to_limits(C.NEUTRAL_CONFIG + 1.0)
    rows = []
    for name in ("time-based limiter (now)", "per-call limiter (before: each call a full tick)"):
        limiter = StepLimiter(limits, C.NEUTRAL_CONFIG)
        q, v, t0, n = limiter.q_cmd.copy(), np.zeros(7), time.monotonic(), 0
        times, qs = [t0], [q]
        while time.monotonic() - t0 < 0.15:
            if name.startswith("time"):
                q = limiter(target)
            else:
                q_next = limit_step(target, q, v, limits)
                v, q = (q_next - q) / limits.dt, q_next
            times.append(time.monotonic())
            qs.append(q)
            n += 1
        qs, elapsed = np.array(qs), times[-1] - times[0]
        mean_speed = np.abs(qs[-1] - qs[0]).max() / elapsed
        rows.append(
            f"| {name} | {n:,} calls in {1e3 * elapsed:.0f} ms | fastest joint's mean speed over the burst"
            f" {mean_speed:.2f} rad/s against a bound of {limits.max_velocity.max():.2f} rad/s |"
        )
    return rows[0], rows[1]


def nan_drill() -> str:
    limiter = StepLimiter(StepLimits(dt=0.04), C.NEUTRAL_CONFIG)
    reading = C.NEUTRAL_CONFIG.copy()
    reading[1] = np.nan
    try:
        limiter.reset(reading)
        said = "accepted"
    except UnsafeCommandError as e:
        said = str(e)
    time.sleep(0.05)
    try:
        sent = limiter(C.NEUTRAL_CONFIG)
        after = f"sent {np.round(sent, 3).tolist()}"
    except UnsafeCommandError as e:
        after = f"refused (`{e}`): nothing sent"
    return f"| NaN joint reading at a hold's reset | `{said}` | next command: {after} |"


def input_drills(tmp: Path, before: str | None) -> list[str]:
    import _input_drills as D

    fx = D.make_fixtures(tmp)
    trees = [("now", ROOT)]
    if before:
        worktree = tmp / f"tree_{before}"
        subprocess.run(["git", "worktree", "add", "--detach", str(worktree), before], cwd=ROOT, check=True)
        trees.insert(0, (f"before ({before})", worktree))
    try:
        results = {name: D.run_drills(tree, fx, tmp / name.split()[0]) for name, tree in trees}
    finally:
        if before:
            subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], cwd=ROOT, check=False)
    names = list(results)
    verdicts = ("lost", "silent", "unclear", "clear", "kept")
    lines = [
        "Bad inputs (`benchmarks/_input_drills.py`): each a real command (the CLIs, `lerobot-train`, or a library"
        " call in a fresh interpreter), judged by what the user is left with. lost: the user's files or the run's"
        " finished work gone; silent: accepted though wrong; unclear: refused with a traceback, several lines, or"
        " without naming the flag or key; clear: one line naming it (exit 2 for a command line); kept: the rerun"
        " done right.",
        "",
        "| " + " | ".join(["totals", *names]) + " |",
        "|---|" + "---|" * len(names),
    ]
    for v in verdicts:
        lines.append(f"| {v} | " + " | ".join(str(sum(o.verdict == v for _, _, o in results[n])) for n in names) + " |")
    lines += ["", "| group | what the user did | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for i, (group, what, _) in enumerate(results[names[-1]]):
        cells = []
        for n in names:
            o = results[n][i][2]
            cells.append(f"**{o.verdict}**: " + o.said.replace("|", "/").replace("`", "'"))
        lines.append(f"| {group} | {what} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="a former commit to run the bad-input drills on too (a git worktree)")
    ap.add_argument("--inputs-only", action="store_true", help="only the bad-input drills")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows = [] if args.inputs_only else [kill_drill(tmp), concurrent_drill(tmp), *burst_drill(), nan_drill()]
        inputs = input_drills(tmp, args.before)
    md = "\n".join(
        [
            "## Fault drills (`benchmarks/bench_faults.py`)",
            "",
            f"Machine: {machine()}. Generation: `{' '.join(ARGS)}`, the counted planning budget.",
            "",
            *(
                ["| drill | what happened | outcome |", "|---|---|---|", *rows, ""]
                if rows
                else ["(crash and concurrency drills: see the previous run of this section)", ""]
            ),
            *inputs,
        ]
    )
    write_section("faults", md)
    print(md)


if __name__ == "__main__":
    main()
