"""Shared benchmark plumbing: timing, the machine description, and rewriting one section of RESULTS.md."""

from __future__ import annotations

import functools
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
ROOT = Path(__file__).resolve().parents[1]
_HEADER = """# Benchmark results

Every figure comes from a command in this folder, run on the machine named in its section. Ratios compare
against a baseline measured in the same process. Rerun everything with `python benchmarks/run_all.py`.
"""


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        cpu = next((line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name")), cpu)
    except OSError:
        pass
    import torch

    return (
        f"{cpu}, {os.cpu_count()} cores, torch {torch.__version__} ({torch.get_num_threads()} threads),"
        f" Python {platform.python_version()}"
    )


def rate(fn: Callable[[], object], items_per_call: int, min_seconds: float = 1.0, warmup: int = 2) -> float:
    """Items per second of `fn`, timed over repeated calls for at least `min_seconds` after warm-up."""
    for _ in range(warmup):
        fn()
    calls, t0 = 0, time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= min_seconds:
            return calls * items_per_call / elapsed


def write_section(name: str, markdown: str) -> None:
    """Replace (or append) the section delimited by `<!-- begin name -->` / `<!-- end name -->`."""
    text = RESULTS.read_text() if RESULTS.exists() else _HEADER
    block = f"<!-- begin {name} -->\n{markdown.strip()}\n<!-- end {name} -->"
    pattern = re.compile(rf"<!-- begin {re.escape(name)} -->.*?<!-- end {re.escape(name)} -->", re.S)
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block + "\n"
    RESULTS.write_text(text)


def cpu_preset_overrides() -> dict:
    """The policy fields of `configs/train_cpu.json` as `AvoidEverythingConfig` keyword arguments."""
    import json

    preset = json.loads((ROOT / "configs" / "train_cpu.json").read_text())["policy"]
    kw = {k: v for k, v in preset.items() if k not in ("type", "device", "push_to_hub")}
    kw["sa_widths"] = tuple(tuple(w) for w in kw["sa_widths"])
    return kw


@functools.cache
def former_module(path: str, rev: str, name: str):
    """The module at `path` as it was at commit `rev`, imported under `name` from a copy of its source (once per
    process): the former implementation, run as the baseline beside the current one in the same process."""
    import importlib.util
    import tempfile

    r = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True, check=False)
    if r.returncode:
        raise RuntimeError(f"the baseline needs the repository's history ({rev}:{path}): {r.stderr.strip()}")
    # A real file, so that numba can cache the former kernels too.
    folder = Path(tempfile.gettempdir()) / f"lae_former_{rev}"
    folder.mkdir(exist_ok=True)
    file = folder / f"{name}.py"
    file.write_text(r.stdout)
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    # Registered before it runs: numba's cache finds a function's module by name when it loads the function.
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
