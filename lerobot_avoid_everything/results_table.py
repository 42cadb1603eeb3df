"""The metrics table of an evaluation's `results.json` as markdown, shared by the evaluation report and the
model card (which lives in the policy layer and must not import the evaluation)."""

from __future__ import annotations

import math

COLUMNS = (
    ("n", "n", "{:d}"),
    ("success_pct", "success % (AE)", "{:.1f}"),
    ("strict_success_pct", "success % (MπNets strict)", "{:.1f}"),
    ("reached_pct", "reached %", "{:.1f}"),
    ("sphere_collision_pct", "collision % (spheres)", "{:.1f}"),
    ("mesh_collision_pct", "collision % (meshes)", "{:.1f}"),
    ("collision_among_reached_pct", "collision % among reached", "{:.1f}"),
    ("collision_agreement_pct", "sphere/mesh agreement %", "{:.1f}"),
    ("self_collision_pct", "self-collision %", "{:.1f}"),
    ("joint_limit_violation_pct", "joint-limit violation %", "{:.1f}"),
    ("position_error_cm", "position error cm", "{:.2f}"),
    ("orientation_error_deg", "orientation error °", "{:.1f}"),
    ("path_length_rad", "path length rad", "{:.2f}"),
    ("ms_per_step", "ms / step", "{:.1f}"),
    ("plan_found_pct", "plan found %", "{:.1f}"),
    ("found_and_collided_pct", "found & collided %", "{:.1f}"),
)


def _cell(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return fmt.format(value)


def markdown_table(results: dict) -> str:
    """One row per method (and per family/problem type under it)."""
    header = "| method | " + " | ".join(title for _, title, _ in COLUMNS) + " |"
    rule = "|---" * (len(COLUMNS) + 1) + "|"
    rows = [header, rule]
    for method, entry in results["methods"].items():
        groups = [(f"**{method}**", entry["summary"])]
        if len(entry["by_group"]) > 1:
            groups += [(f"{method} · {g}", summary) for g, summary in entry["by_group"].items()]
        for name, summary in groups:
            rows.append(f"| {name} | " + " | ".join(_cell(summary.get(k), fmt) for k, _, fmt in COLUMNS) + " |")
    return "\n".join(rows)
