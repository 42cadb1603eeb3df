"""The tables of an evaluation's `results.json` as markdown, shared by the evaluation report, its command line,
the demo and the model card (which lives in the policy layer and must not import the evaluation).

Success per problem type comes first everywhere: a policy that reaches only the neutral pose (a third of the
problems) must not read as one that reaches a third of everything."""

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
    # From depth: a collision with geometry the cloud shows, or only with geometry it does not.
    ("seen_collision_pct", "collision % with seen geometry", "{:.1f}"),
    ("unseen_collision_pct", "collision % with unseen geometry only", "{:.1f}"),
    # The run-time guard (method `policy_guarded`): steps it changed (projected or shortened) or held.
    ("guard_changed_step_pct", "guard changed % of steps", "{:.1f}"),
    ("guard_held_step_pct", "guard held % of steps", "{:.1f}"),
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


PROBLEM_TYPE_ORDER = ("neutral-goal", "neutral-start", "task-oriented")


def _by_family_and_type(entry: dict) -> dict[str, dict[str, list[dict]]]:
    out: dict[str, dict[str, list[dict]]] = {}
    for e in entry["episodes"]:
        out.setdefault(e["family"], {}).setdefault(e["problem_type"], []).append(e)
    return out


def _types(results: dict) -> list[str]:
    seen = {e["problem_type"] for entry in results["methods"].values() for e in entry["episodes"]}
    return [t for t in PROBLEM_TYPE_ORDER if t in seen] + sorted(seen - set(PROBLEM_TYPE_ORDER))


def _pct(episodes: list[dict], key: str) -> str:
    return f"{100.0 * sum(bool(e[key]) for e in episodes) / len(episodes):.1f}" if episodes else "–"


def type_table(results: dict) -> str:
    """Success % (AE) per problem type, one row per method and family, with the count of each cell, then all
    problems and the collision rate (sphere model)."""
    types = _types(results)
    rows = [
        "| method | family | " + " | ".join(f"{t} success %" for t in types) + " | all success % | collision % |",
        "|---" * (len(types) + 4) + "|",
    ]
    for method, entry in results["methods"].items():
        for family, groups in sorted(_by_family_and_type(entry).items()):
            every = [e for g in groups.values() for e in g]
            cells = [f"{_pct(groups.get(t, []), 'success')} (n={len(groups.get(t, []))})" for t in types]
            rows.append(
                f"| {method} | {family} | "
                + " | ".join(cells)
                + f" | {_pct(every, 'success')} (n={len(every)}) | {_pct(every, 'sphere_collision')} |"
            )
    return "\n".join(rows)


def guard_step_pct(episodes: list[dict]) -> tuple[float, float] | None:
    """`(changed %, held %)` of the steps of guarded episodes (`guard_changed_steps`, `guard_held_steps`), or None
    for episodes of a method without the guard."""
    if not episodes or "guard_changed_steps" not in episodes[0]:
        return None
    steps = max(1, sum(e["steps"] for e in episodes))
    changed = 100.0 * sum(e["guard_changed_steps"] for e in episodes) / steps
    return changed, 100.0 * sum(e["guard_held_steps"] for e in episodes) / steps


def summary_lines(results: dict) -> list[str]:
    """One line per method and family: success per problem type first, then overall and collisions."""
    lines = []
    for method, entry in results["methods"].items():
        for family, groups in sorted(_by_family_and_type(entry).items()):
            every = [e for g in groups.values() for e in g]
            per_type = ", ".join(f"{t} {_pct(groups[t], 'success')} %" for t in _types(results) if t in groups)
            line = (
                f"{method} · {family}: success by type {per_type}; all {_pct(every, 'success')} %"
                f" of {len(every)}, collisions {_pct(every, 'sphere_collision')} %"
            )
            shares = guard_step_pct(every)
            if shares:
                line += f"; the guard changed {shares[0]:.1f} % and held {shares[1]:.1f} % of the steps"
            lines.append(line)
    return lines
