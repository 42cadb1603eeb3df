"""Writing an evaluation: results.json, a markdown table, plots and rendered rollouts a person can look at."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from lerobot_avoid_everything.results_table import markdown_table, type_table


def _plots(results: dict, out: Path, horizon: int) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    fig, ax = plt.subplots(figsize=(6, 4))
    steps = np.arange(horizon + 1)
    for method, entry in results["methods"].items():
        done = [e["reached_step"] for e in entry["episodes"] if e["success"]]
        n = max(1, len(entry["episodes"]))
        ax.plot(steps, [100.0 * sum(d <= t for d in done) / n for t in steps], label=method)
    ax.set(xlabel="step", ylabel="success % (AE) by this step", title="Success against step")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "success_vs_step.png", dpi=100)
    files.append("success_vs_step.png")
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    for method, entry in results["methods"].items():
        axes[0].hist([e["position_error_cm"] for e in entry["episodes"]], bins=20, alpha=0.6, label=method)
        axes[1].hist([e["orientation_error_deg"] for e in entry["episodes"]], bins=20, alpha=0.6, label=method)
    axes[0].set(xlabel="final position error, cm", ylabel="episodes")
    axes[1].set(xlabel="final orientation error, °")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out / "error_histograms.png", dpi=100)
    files.append("error_histograms.png")
    plt.close(fig)
    return files


def _gifs(rollouts: dict, out: Path, fps: int) -> list[str]:
    from PIL import Image

    files = []
    for method, runs in rollouts.items():
        for i, run in enumerate(runs):
            if not run["frames"]:
                continue
            images = [Image.fromarray(f) for f in run["frames"]]
            name = f"rollout_{method}_{i}.gif"
            images[0].save(out / name, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
            files.append(name)
    return files


def write_results(results: dict, out: Path) -> None:
    """`results.json`, replaced atomically: a crash later in the evaluation keeps every finished method."""
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(results, indent=2, default=float))
    os.replace(tmp, out / "results.json")


def write_report(results: dict, rollouts: dict, out: Path, fps: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    horizon = results["settings"]["episode_length"]
    results["files"] = _plots(results, out, horizon) + _gifs(rollouts, out, fps)
    write_results(results, out)
    s = results["settings"]
    md = (
        f"# Evaluation ({s['obs_type']} observation, {s['episode_length']}-step protocol)\n\n"
        "Success (AE): reached (1 cm, 15°) with no sphere-model collision up to that step. Success (MπNets"
        " strict): reached at the end, no mesh collision, self-collision or joint-limit violation at any step.\n\n"
        "## Success by problem type\n\n"
        f"{type_table(results)}\n\n"
        "## Every metric\n\n"
        f"{markdown_table(results)}\n"
    )
    (out / "results.md").write_text(md)
