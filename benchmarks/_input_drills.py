"""Bad-input drills for `bench_faults.py`: a user's mistakes, each run as a real command on a source tree.

Every drill is what a user would type (a CLI, `lerobot-train`, or a library call in a fresh interpreter) and is
judged by what the user is left with:
- lost: something the user had on disk, or the run's finished work, is gone;
- silent: accepted (exit 0, or a value taken) although it is wrong;
- unclear: refused, but with a traceback, several lines, or without naming the offending flag or key;
- clear: refused on one line naming it (exit 2 for a command line), nothing lost;
- kept: the rerun drill done right: exit 0, the user's files still there.

`run_drills(tree, fixtures)` runs every drill with `tree` first on `PYTHONPATH`, so the same drills measure
the current code and a former commit checked out as a git worktree.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

Q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


@dataclass
class Outcome:
    verdict: str  # lost / silent / unclear / clear / kept
    said: str  # the line the user saw (or what happened)


def _env(tree: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(tree), "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}


def _run(tree: Path, cmd: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    proc = subprocess.Popen(
        cmd, cwd=tree, env=_env(tree), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        err += "\n(drill timed out)"
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _module(tree: Path, module: str, args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    return _run(tree, [sys.executable, "-m", module, *args], timeout)


def _user_lines(stderr: str) -> list[str]:
    """stderr without LeRobot's and the libraries' log lines (INFO, WARNING), which are not the answer."""
    skip = ("INFO", "WARNING", "warnings.warn", "UserWarning", "  warnings")
    return [line for line in stderr.strip().splitlines() if line.strip() and not any(s in line[:40] for s in skip)]


def judge_cli(r: subprocess.CompletedProcess, expected: str) -> Outcome:
    lines = _user_lines(r.stderr)
    last = lines[-1] if lines else "(nothing)"
    if r.returncode == 0:
        return Outcome("silent", f"exit 0; {last[:120]}")
    if r.returncode == 2 and len(lines) == 1 and expected in lines[0] and "Traceback" not in r.stderr:
        return Outcome("clear", lines[0][:160])
    return Outcome("unclear", f"exit {r.returncode}, {len(lines)} lines: {last[:120]}")


def judge_py(r: subprocess.CompletedProcess, expected: str) -> Outcome:
    """A library call's script prints ACCEPTED <value> or REFUSED <exception>: <message>."""
    out = (r.stdout.strip().splitlines() or ["(nothing)"])[-1]
    if out.startswith("ACCEPTED"):
        return Outcome("silent", out[:160])
    if out.startswith("REFUSED") and expected in out:
        return Outcome("clear", out[len("REFUSED ") : 170])
    return Outcome("unclear", (out if r.returncode == 0 else (_user_lines(r.stderr) or ["?"])[-1])[:160])


def _py(tree: Path, code: str, expected: str) -> Outcome:
    script = (
        "import sys, numpy as np, torch\n"
        "try:\n"
        + "".join(f"    {line}\n" for line in code.strip().splitlines())
        + "    print('ACCEPTED', repr(value)[:100])\n"
        "except Exception as exc:\n"
        "    print('REFUSED', type(exc).__name__ + ':', ' '.join(str(exc).split()))\n"
    )
    return judge_py(_run(tree, [sys.executable, "-c", script]), expected)


# -- fixtures made once with the current code --------------------------------------------------------------
def make_fixtures(tmp: Path) -> dict:
    import h5py

    from lerobot_avoid_everything.checkpoints import cpu_checkpoint
    from lerobot_avoid_everything.data.generation import GenerationConfig, build
    from lerobot_avoid_everything.data.writer import Episode, write_dataset
    from lerobot_avoid_everything.robot import constants as C

    data = tmp / "fixture_data"
    cfg = GenerationConfig(family="tabletop", num_scenes=2, problems_per_scene=2, seed=3, expert={"time_limit": 0.3})
    build(cfg, data, "local/drill", progress=False)
    traj = np.linspace(C.NEUTRAL_CONFIG, C.NEUTRAL_CONFIG + 0.1, 8)
    bad = traj.copy()
    bad[5, 1] = np.nan
    target = np.array([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0])
    box = np.array([[0.6, 0.0, 0.2, 1, 0, 0, 0, 0.2, 0.2, 0.2]])
    episodes = [Episode(t, target, box, np.zeros((0, 9)), "tabletop/drill") for t in (traj, traj, bad)]
    nan = tmp / "fixture_nan"
    write_dataset(nan, "local/nan", episodes, 18, 40, 16, progress=False)
    stats = nan / "meta" / "stats.json"  # statistics of a sample that missed the NaN frame
    stats.write_text(stats.read_text().replace("NaN", "0.0"))
    n, horizon = 40, 30
    sols = np.tile(np.linspace(-0.2, 0.2, horizon)[None, :, None], (n, 1, 7)) + np.asarray(Q)
    ref = tmp / "fixture_ref.hdf5"
    with h5py.File(ref, "w") as f:
        f["global_solutions"], f["global_solutions_lengths"] = sols, np.full(n, horizon)
        f["cuboid_centers"] = np.tile([0.6, 0.0, 0.2], (n, 2, 1))
        f["cuboid_dims"] = np.full((n, 2, 3), 0.1)
        f["cuboid_quaternions"] = np.tile([1.0, 0, 0, 0], (n, 2, 1))
        f["cylinder_centers"] = np.zeros((n, 1, 3))
        f["cylinder_radii"] = np.zeros((n, 1, 1))
        f["cylinder_heights"] = np.zeros((n, 1, 1))
        f["cylinder_quaternions"] = np.zeros((n, 1, 4))
    return {"data": data, "nan": nan, "ref": ref, "checkpoint": cpu_checkpoint(), "tmp": tmp}


def _ref_variant(fx: dict, name: str, change: Callable) -> Path:
    import h5py

    path = fx["tmp"] / f"ref_{name}.hdf5"
    path.write_bytes(fx["ref"].read_bytes())
    with h5py.File(path, "r+") as f:
        change(f)
    return path


def _replace(f, key, value):
    del f[key]
    f[key] = value


# -- the drills ----------------------------------------------------------------------------------------
def rerun_keeps_user_files(tree: Path, fx: dict, work: Path) -> Outcome:
    root = work / "ds"
    args = [
        "--family",
        "tabletop",
        "--num-scenes",
        "1",
        "--problems-per-scene",
        "1",
        "--seed",
        "4",
        "--root",
        str(root),
    ]
    first = _module(tree, "dataset_builders.generate", args)
    if first.returncode:
        return Outcome("unclear", f"first run failed: {_user_lines(first.stderr)[-1:]}")
    (root / "notes.txt").write_text("mine")
    (root / "analysis").mkdir()
    (root / "analysis" / "plot.py").write_text("print(1)")
    r = _module(tree, "dataset_builders.generate", args)
    kept = (root / "notes.txt").exists() and (root / "analysis" / "plot.py").exists()
    if not kept:
        return Outcome("lost", f"exit {r.returncode}; notes.txt and analysis/ deleted")
    return Outcome("kept" if r.returncode == 0 else "unclear", f"exit {r.returncode}; notes.txt and analysis/ kept")


def foreign_partial(tree: Path, fx: dict, work: Path) -> Outcome:
    partial = work / "ds.partial"
    partial.mkdir()
    (partial / "draft.txt").write_text("someone's")
    args = ["--family", "tabletop", "--num-scenes", "1", "--problems-per-scene", "1", "--root", str(work / "ds")]
    r = _module(tree, "dataset_builders.generate", args)
    if not (partial / "draft.txt").exists():
        return Outcome("lost", f"exit {r.returncode}; {partial.name}/draft.txt deleted")
    return judge_cli(r, "ds.partial")


def two_converters(tree: Path, fx: dict, work: Path) -> Outcome:
    root = work / "ref"
    cmd = [sys.executable, "-m", "dataset_builders.convert_reference", str(fx["ref"]), "--root", str(root)]
    first = subprocess.Popen(cmd, cwd=tree, env=_env(tree), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = work / "ref.partial"
    t0 = time.monotonic()
    while not partial.exists() and first.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.02)
    second = _run(tree, cmd)
    _, first_err = first.communicate(timeout=600)
    if first.returncode not in (0, 2):
        return Outcome(
            "lost", f"the first converter died (exit {first.returncode}): {_user_lines(first_err)[-1][:100]}"
        )
    if second.returncode == 0:
        return Outcome("silent", "both exit 0: the second replaced the first's write")
    return judge_cli(second, "another run")


def _finetune(fx: dict, work: Path, *flags: str) -> list[str]:
    own = [] if any(f.startswith("--validation_rollouts") for f in flags) else ["--validation_rollouts=4"]
    return [
        f"--policy.path={fx['checkpoint']}",
        "--dataset.repo_id=local/drill",
        f"--dataset.root={fx['data']}",
        f"--output_dir={work / 'ft'}",
        "--steps=2",
        "--batch_size=2",
        "--num_workers=0",
        "--rope.rollout_batch_size=4",
        "--rope.horizon=10",
        "--wandb.enable=false",
        *own,
        *flags,
    ]


def finetune_drill(flag: str, expected: str) -> Callable:
    def drill(tree: Path, fx: dict, work: Path) -> Outcome:
        r = _module(tree, "lerobot_avoid_everything.finetune", _finetune(fx, work, flag))
        ckpt = work / "ft" / "checkpoints"
        if r.returncode not in (0, 2) and not ckpt.exists():
            return Outcome(
                "lost", f"trained, then exit {r.returncode}: no checkpoint ({_user_lines(r.stderr)[-1][:90]})"
            )
        return judge_cli(r, expected)

    return drill


def lerobot_train_nan(tree: Path, fx: dict, work: Path) -> Outcome:
    tiny = json.loads((tree / "configs" / "policy_tiny.json").read_text())
    args = [
        "--policy.type=avoid_everything",
        "--dataset.repo_id=local/nan",
        f"--dataset.root={fx['nan']}",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        "--batch_size=2",
        "--num_workers=0",
        "--steps=2",
        f"--output_dir={work / 'train'}",
        "--wandb.enable=false",
        *(f"--policy.{k}={json.dumps(v).replace(' ', '')}" for k, v in tiny.items()),
    ]
    r = _run(tree, [str(Path(sys.executable).with_name("lerobot-train")), *args])
    if r.returncode == 0:
        return Outcome("silent", "exit 0: trained 2 steps on a NaN frame")
    last = (_user_lines(r.stderr) or ["?"])[-1]
    # lerobot-train is LeRobot's CLI: it prints a traceback for any error. Clear: refused before the first
    # update, the last line naming the key, episode and frame.
    ok = "is not finite at episode" in last and not (work / "train" / "checkpoints").exists()
    return Outcome("clear" if ok else "unclear", last[:160])


def evaluation_drill(args: list[str], expected: str) -> Callable:
    def drill(tree: Path, fx: dict, work: Path) -> Outcome:
        folder = work / "noweights"
        folder.mkdir(exist_ok=True)
        (folder / "config.json").write_text(json.dumps({"type": "avoid_everything"}))
        argv = [a.replace("{noweights}", str(folder)) for a in args]
        t0 = time.monotonic()
        r = _module(tree, "lerobot_avoid_everything.evaluation", [*argv, "--output-dir", str(work / "eval")])
        out = judge_cli(r, expected)
        if out.verdict != "clear" and r.returncode != 0:
            out.said += f" (after {time.monotonic() - t0:.0f} s of baselines)"
        return out

    return drill


def cli_drill(module: str, args: list[str], expected: str, root: bool = False) -> Callable:
    def drill(tree: Path, fx: dict, work: Path) -> Outcome:
        argv = [a.format(**{k: str(v) for k, v in fx.items()}) for a in args]
        if root:
            argv += ["--root", str(work / "out")]
        return judge_cli(_module(tree, module, argv), expected)

    return drill


def converter_drill(name: str, change: Callable, expected: str) -> Callable:
    def drill(tree: Path, fx: dict, work: Path) -> Outcome:
        path = _ref_variant(fx, name, change) if change else fx["tmp"] / "not_hdf5.hdf5"
        if change is None:
            path.write_text("not an HDF5 file")
        r = _module(tree, "dataset_builders.convert_reference", [str(path), "--root", str(work / "out")])
        return judge_cli(r, expected)

    return drill


def converter_without_h5py(tree: Path, fx: dict, work: Path) -> Outcome:
    code = (
        "import sys; sys.modules['h5py'] = None\n"
        "from dataset_builders.convert_reference import main\n"
        f"main([{str(fx['ref'])!r}, '--root', {str(work / 'out')!r}])\n"
    )
    return judge_cli(_run(tree, [sys.executable, "-c", code]), "[convert]")


def py_drill(code: str, expected: str) -> Callable:
    return lambda tree, fx, work: _py(tree, code, expected)


def _policy_code(change: str, call: str = "policy.select_action(batch)") -> str:
    return f"""
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_avoid_everything.policy.configuration_avoid_everything import AvoidEverythingConfig
from lerobot_avoid_everything.policy.modeling_avoid_everything import AvoidEverythingPolicy
feats = {{"observation.state": (7,), "observation.target": (7,), "observation.goal": (7,), "observation.scene.cuboids": (40, 10), "observation.scene.cylinders": (16, 9)}}
import json
tiny = json.load(open("configs/policy_tiny.json"))
sa = tuple(tuple(w) for w in tiny.pop("sa_widths"))
cfg = AvoidEverythingConfig(input_features={{k: PolicyFeature(FeatureType.STATE, s) for k, s in feats.items()}}, output_features={{"action": PolicyFeature(FeatureType.ACTION, (7,))}}, device="cpu", deterministic=True, **tiny)
cfg.sa_widths = sa
policy = AvoidEverythingPolicy(cfg)
q = torch.tensor([{Q}])
cub = torch.zeros(1, 40, 10); cub[0, 0] = torch.tensor([0.6, 0, 0.2, 1, 0, 0, 0, 0.2, 0.2, 0.2])
batch = {{"observation.state": q.clone(), "observation.goal": q.clone(), "observation.target": torch.tensor([[0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0]]), "observation.scene.cuboids": cub, "observation.scene.cylinders": torch.zeros(1, 16, 9), "action": q.clone()}}
{change}
value = {call}
"""


_JOINT = "from lerobot_avoid_everything.real.safety import check_target\n"
_SEND = (
    "from lerobot_avoid_everything.real.franka_panda import _joint_vector\n"
    "from lerobot_avoid_everything.real.config_franka_panda import JOINT_KEYS\n"
)
_FT = "lerobot_avoid_everything.finetune"
_GEN = "dataset_builders.generate"


def drills() -> list[tuple[str, str, Callable]]:
    """(group, what the user did, drill)."""
    return [
        (
            "data destroyed",
            "rerun `generate` into its own dataset after adding notes.txt and analysis/",
            rerun_keeps_user_files,
        ),
        ("data destroyed", "a `<root>.partial` folder someone else made", foreign_partial),
        ("data destroyed", "two `convert_reference` runs on one root at once", two_converters),
        (
            "work thrown away",
            "`finetune --validation_rollouts=0`",
            finetune_drill("--validation_rollouts=0", "--validation_rollouts"),
        ),
        (
            "work thrown away",
            "`finetune --validation_rollouts=-1`",
            finetune_drill("--validation_rollouts=-1", "--validation_rollouts"),
        ),
        (
            "work thrown away",
            "`evaluation` with a missing Hub id (offline), expert first",
            evaluation_drill(
                ["--methods", "expert", "policy", "--policy-path", "you/missing", "--num-problems", "2"],
                "--policy-path",
            ),
        ),
        (
            "work thrown away",
            "`evaluation` of a folder with config.json and no weights",
            evaluation_drill(
                ["--methods", "expert", "policy", "--policy-path", "{noweights}", "--num-problems", "2"],
                "model.safetensors",
            ),
        ),
        ("work thrown away", "`lerobot-train` on a NaN frame that stats.json does not show", lerobot_train_nan),
        (
            "silently wrong",
            "`check_target` of a complex array",
            py_drill(_JOINT + f"value = check_target(np.array({Q}) + 0.5j)", "real"),
        ),
        (
            "silently wrong",
            "`check_target` of numpy bools",
            py_drill(_JOINT + "value = check_target(np.ones(7, dtype=bool))", "real"),
        ),
        (
            "silently wrong",
            "`check_target` of numeric strings",
            py_drill(_JOINT + f"value = check_target([str(v) for v in {Q}])", "real"),
        ),
        (
            "silently wrong",
            "`send_action` with a complex joint",
            py_drill(
                _SEND + f"value = _joint_vector(dict(zip(JOINT_KEYS, [np.complex128(1j), *{Q[1:]}])))", "panda_joint1"
            ),
        ),
        (
            "silently wrong",
            "`send_action` with a numeric string",
            py_drill(_SEND + f"value = _joint_vector(dict(zip(JOINT_KEYS, ['0.1', *{Q[1:]}])))", "panda_joint1"),
        ),
        (
            "silently wrong",
            "`StepLimits(dt=inf)`",
            py_drill(
                "from lerobot_avoid_everything.real.safety import StepLimits\nvalue = StepLimits(dt=float('inf'))", "dt"
            ),
        ),
        (
            "silently wrong",
            "policy state 1 rad past a limit",
            py_drill(_policy_code("batch['observation.state'][0, 3] = 1.0"), "observation.state"),
        ),
        (
            "silently wrong",
            "policy state 1e6 rad",
            py_drill(_policy_code("batch['observation.state'][0, 3] = 1e6"), "observation.state"),
        ),
        (
            "silently wrong",
            "policy obstacle size 1e6 m",
            py_drill(_policy_code("batch['observation.scene.cuboids'][0, 0, 7] = 1e6"), "observation.scene.cuboids"),
        ),
        (
            "silently wrong",
            "policy `forward` with a 1e3 rad action",
            py_drill(_policy_code("batch['action'][0, 0] = 1e3\npolicy.train()", "float(policy(batch)[0])"), "action"),
        ),
        (
            "silently wrong",
            "`evaluation --episode-length 0`",
            cli_drill(
                "lerobot_avoid_everything.evaluation",
                ["--methods", "expert", "--num-problems", "1", "--episode-length", "0", "--output-dir", "{tmp}/eval0"],
                "--episode-length",
            ),
        ),
        ("silently wrong", "`finetune --time_budget_s=-5`", finetune_drill("--time_budget_s=-5", "--time_budget_s")),
        (
            "silently wrong",
            "`finetune --target_collision_pct=-10`",
            finetune_drill("--target_collision_pct=-10", "--target_collision_pct"),
        ),
        (
            "silently wrong",
            "converter: float lengths (20.7)",
            converter_drill(
                "float", lambda f: _replace(f, "global_solutions_lengths", np.full(40, 20.7)), "whole number"
            ),
        ),
        (
            "silently wrong",
            "converter: a negative cuboid size",
            converter_drill("negative", lambda f: f["cuboid_dims"].__setitem__((1, 0, 2), -0.1), "negative size"),
        ),
        (
            "silently wrong",
            "converter: a 2.5 rad jump between frames",
            converter_drill(
                "jump",
                lambda f: f["global_solutions"].__setitem__(
                    (0, slice(15, None), 0), f["global_solutions"][0, 15:, 0] + 2.5
                ),
                "--max-joint-step",
            ),
        ),
        (
            "unreadable",
            "`reach --timeout_s=-1`",
            cli_drill(
                "lerobot_avoid_everything.real.reach",
                ["--policy_path={checkpoint}", "--dry_run=true", "--timeout_s=-1"],
                "--timeout_s",
            ),
        ),
        (
            "unreadable",
            "`reach --policy_path` to a missing folder",
            cli_drill(
                "lerobot_avoid_everything.real.reach", ["--policy_path={tmp}/none", "--dry_run=true"], "--policy_path"
            ),
        ),
        ("unreadable", "`generate --num-scenes 0`", cli_drill(_GEN, ["--num-scenes", "0"], "--num-scenes", root=True)),
        (
            "unreadable",
            "`generate --split 0.5 0.5 0.5`",
            cli_drill(_GEN, ["--split", "0.5", "0.5", "0.5"], "--split", root=True),
        ),
        (
            "unreadable",
            "converter: 2-column `cuboid_dims`",
            converter_drill("dims", lambda f: _replace(f, "cuboid_dims", np.full((40, 2, 2), 0.1)), "cuboid_dims"),
        ),
        (
            "unreadable",
            "converter: `lengths` shorter than N",
            converter_drill(
                "short", lambda f: _replace(f, "global_solutions_lengths", np.full(10, 30)), "global_solutions_lengths"
            ),
        ),
        (
            "unreadable",
            "converter: N = 0",
            converter_drill("empty", lambda f: [_replace(f, k, f[k][()][:0]) for k in list(f.keys())], "N = 0"),
        ),
        ("unreadable", "converter: a file that is not HDF5", converter_drill("text", None, "not_hdf5.hdf5")),
        ("unreadable", "converter without h5py (the default install)", converter_without_h5py),
    ]


def run_drills(tree: Path, fx: dict, work: Path, progress=print) -> list[tuple[str, str, Outcome]]:
    import _fault_drills

    rows = []
    for i, (group, what, drill) in enumerate(drills() + _fault_drills.drills()):
        folder = work / f"drill_{i:02d}"
        folder.mkdir(parents=True)
        t0 = time.monotonic()
        try:
            outcome = drill(tree, fx, folder)
        except Exception as exc:  # a drill that cannot run is reported, not hidden
            outcome = Outcome("unclear", f"drill error {type(exc).__name__}: {exc}"[:160])
        progress(f"  [{tree.name}] {what}: {outcome.verdict} ({time.monotonic() - t0:.0f} s)")
        rows.append((group, what, outcome))
    return rows
