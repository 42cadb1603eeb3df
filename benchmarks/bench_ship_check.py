"""Does a fine-tuned checkpoint beat the shipped one on every type? Paired on the same problems (issue "The network
itself collides less").

At 100 problems per family, a fine-tuning stage's few points up or down on one problem type sit inside both
checkpoints' intervals, so "better per type" cannot be read off two independent tables. This benchmark runs the
shipped checkpoint and each candidate (`--candidate LABEL=PATH`), the network alone, on the same fresh problems: the
guard benchmark's test problems (seed 33000, `--problems` per family) and `--extra` more per family of a seed no
other benchmark uses (35000), fully observed on the four families and from the depth camera on tabletop and cubby.
Each problem is then a pair: for every family and type, both rates, the paired difference with its 95 % interval
(Wald, on the per-problem differences) and McNemar's exact two-sided p (which only the problems where the two
checkpoints differ move), for success and for sphere collisions.

The rule it applies, written beside the table: a candidate is *shippable* when no row of it loses success
significantly (p < 0.05): no family x type and no family, fully observed or from depth, and neither pool (every fully
observed problem, every depth one); and at least one pool gains success or cuts sphere collisions significantly. Evaluations land under
`outputs/bench_ship_check/eval/` (a rerun reuses the finished ones; link another benchmark's evaluations of the same
checkpoint, problems and seed there to skip them) and the tables in RESULTS.md, section `--section`.

A row near the line is rechecked on problems no check has seen: `--problems 0 --extra N --extra-seed S` with
`--families` and `--depth-families` naming only its families; the verdict then speaks for those rows alone.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import machine, write_section  # noqa: E402
from bench_guard import SEED as TEST_SEED  # noqa: E402
from bench_guard import TYPES, _rate  # noqa: E402
from bench_guard import evaluate as run_eval  # noqa: E402

from lerobot_avoid_everything.checkpoints import CPU_CHECKPOINT  # noqa: E402

EXTRA_SEED = 35000  # training data uses small seeds, validation 34000, the test 33000
FAMILIES = ("tabletop", "cubby", "merged_cubby", "dresser")
DEPTH_FAMILIES = ("tabletop", "cubby")
SHIPPED = "pretrained (shipped)"
ALPHA = 0.05


def slug(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def episodes(ckpt: Path, label: str, family: str, obs: str, sets: list[tuple[int, int]], work: Path) -> list[dict]:
    """The checkpoint's episodes on every (seed, problems) set of `family`, in problem order: the same problems,
    in the same order, for every checkpoint (a problem's admissibility does not depend on the policy)."""
    eps = []
    for seed, n in sets:
        if n:
            out = work / "eval" / f"{slug(label)}_{family}_{obs}_{seed}"
            eps += run_eval(str(ckpt), family, obs, n, ("policy",), out, seed)["methods"]["policy"]["episodes"]
    return eps


def paired(base: list[dict], cand: list[dict], key: str) -> dict:
    """The candidate's rate of `key` minus the baseline's on the same problems: difference (points), its 95 %
    Wald interval on the per-problem differences, and McNemar's exact two-sided p on the discordant pairs."""
    from scipy.stats import binomtest

    if len(base) != len(cand) or any(
        (a["family"], a["problem_type"]) != (b["family"], b["problem_type"]) for a, b in zip(base, cand, strict=True)
    ):
        raise ValueError("paired episodes must be of the same problems, in the same order")
    n = len(base)
    gained = sum(bool(b[key]) and not bool(a[key]) for a, b in zip(base, cand, strict=True))
    lost = sum(bool(a[key]) and not bool(b[key]) for a, b in zip(base, cand, strict=True))
    d = (gained - lost) / n
    half = 1.96 * max((gained + lost) / n - d * d, 0.0) ** 0.5 / n**0.5
    p = binomtest(gained, gained + lost).pvalue if gained + lost else 1.0
    return {"n": n, "diff": 100 * d, "lo": 100 * (d - half), "hi": 100 * (d + half), "p": p}


def _diff(c: dict) -> str:
    return f"{c['diff']:+.0f} [{c['lo']:+.0f}, {c['hi']:+.0f}], p = {c['p']:.2g}"


def verdict(groups: dict[str, tuple[list, list]], pools: dict[str, tuple[list, list]]) -> tuple[bool, list[str]]:
    """The rule above on `groups` (the family x type rows and the family rows) and `pools` (one per observation),
    each `name: (shipped episodes, candidate episodes)`: whether the candidate is shippable, and why, one line per
    reason."""
    why = []
    for name, (a, b) in {**groups, **pools}.items():
        c = paired(a, b, "success")
        if c["diff"] < 0 and c["p"] < ALPHA:
            why.append(f"loses success on {name}: {_diff(c)}")
    gains = []
    for name, pair in pools.items():
        s, k = paired(*pair, "success"), paired(*pair, "sphere_collision")
        gains += [f"{name}: success {_diff(s)}"] if s["diff"] > 0 and s["p"] < ALPHA else []
        gains += [f"{name}: collisions {_diff(k)}"] if k["diff"] < 0 and k["p"] < ALPHA else []
    if not gains:
        why.append("no pool gains success or cuts collisions significantly")
    return not why, why or [*gains, "no family x type, family nor pool loses success significantly"]


HEAD = (
    "| family, type | n | shipped success % | candidate success % | success, points [95 %], McNemar p |"
    " shipped collisions % | candidate collisions % | collisions, points [95 %], McNemar p |"
    " shipped reached % | candidate reached % |\n" + "|---" * 10 + "|"
)


def row(name: str, a: list[dict], b: list[dict]) -> str:
    s, k = paired(a, b, "success"), paired(a, b, "sphere_collision")
    cells = [name, str(s["n"]), _rate(a, "success"), _rate(b, "success"), _diff(s)]
    cells += [_rate(a, "sphere_collision"), _rate(b, "sphere_collision"), _diff(k)]
    cells += [_rate(a, "reached"), _rate(b, "reached")]  # a success lost with no collision gained is a reach lost
    return "| " + " | ".join(cells) + " |"


def by_type(a: list[dict], b: list[dict]) -> dict[str, tuple[list, list]]:
    """One family's paired episodes split by problem type."""
    keep = {t: [i for i, e in enumerate(a) if e["problem_type"] == t] for t in TYPES}
    return {t: ([a[i] for i in idx], [b[i] for i in idx]) for t, idx in keep.items()}


def compare(plan: list[tuple[str, str]], shipped: dict, candidate: dict) -> tuple[bool, list[str], str]:
    """The verdict, its reasons and the table: a row per family x type, per family, and per observation pooled."""
    groups, pools, rows = {}, {}, []
    for obs in ("scene", "depth"):
        pool_a, pool_b = [], []
        for family in (f for f, o in plan if o == obs):
            a, b = shipped[family, obs], candidate[family, obs]
            name = family if obs == "scene" else f"{family} from depth"
            for t, pair in by_type(a, b).items():
                groups[f"{name}, {t}"] = pair
                rows.append(row(f"{name}, {t}", *pair))
            groups[name] = (a, b)
            rows.append(row(f"**{name}**", a, b))
            pool_a, pool_b = pool_a + a, pool_b + b
        if pool_a:
            name = "all, fully observed" if obs == "scene" else "all, from depth"
            pools[name] = (pool_a, pool_b)
            rows.append(row(f"**{name}**", pool_a, pool_b))
    ok, why = verdict(groups, pools)
    return ok, why, HEAD + "\n" + "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidate", action="append", required=True, help="LABEL=PATH to a checkpoint folder")
    ap.add_argument("--problems", type=int, default=100, help="test problems per family (seed 33000)")
    ap.add_argument("--extra", type=int, default=300, help="more problems per family (seed --extra-seed)")
    ap.add_argument(
        "--extra-seed",
        type=int,
        default=EXTRA_SEED,
        help="the --extra problems' seed: another one, with --problems 0, rechecks rows on problems no check has seen",
    )
    ap.add_argument("--families", nargs="+", choices=FAMILIES, default=list(FAMILIES), help="paired fully observed")
    ap.add_argument(
        "--depth-families",
        nargs="*",
        choices=DEPTH_FAMILIES,
        default=list(DEPTH_FAMILIES),
        help="paired from the depth camera (the flag alone: none)",
    )
    ap.add_argument("--work", type=Path, default=Path("outputs/bench_ship_check"))
    ap.add_argument("--section", default="ship_check", help="RESULTS.md section to write")
    args = ap.parse_args()
    candidates = {}
    for spec in args.candidate:
        label, _, path = spec.rpartition("=")  # a label may hold "=" ("r = 0.5"), a path seldom does
        if not label or not (Path(path) / "config.json").exists():
            raise SystemExit(f"--candidate {spec!r}: expected LABEL=PATH to a checkpoint folder with config.json")
        candidates[label] = Path(path)
    n = args.problems + args.extra
    if n <= 0:
        ap.error(f"--problems {args.problems} --extra {args.extra}: no problems to pair")
    work = args.work.resolve()
    sets = [(TEST_SEED, args.problems), (args.extra_seed, args.extra)]
    plan = [(f, "scene") for f in args.families] + [(f, "depth") for f in args.depth_families]
    # The rule is only the ship rule on every family and both observations; on fewer it judges those rows alone.
    full = set(plan) == {(f, "scene") for f in FAMILIES} | {(f, "depth") for f in DEPTH_FAMILIES}
    passed, failed = ("**shippable**", "not shippable") if full else ("**passes on these rows**", "fails on these rows")
    shipped = {fo: episodes(CPU_CHECKPOINT, SHIPPED, *fo, sets, work) for fo in plan}
    parts = []
    for label, ckpt in candidates.items():
        ok, why, tab = compare(plan, shipped, {fo: episodes(ckpt, label, *fo, sets, work) for fo in plan})
        lines = "\n".join(f"- {w}" for w in why)
        parts.append(f"### {label}: {passed if ok else failed}\n\n{lines}\n\n{tab}")
    cands = " ".join(f"--candidate '{k}=<path>'" for k in candidates)
    flags = f"--problems {args.problems} --extra {args.extra}"
    flags += f" --extra-seed {args.extra_seed}" if args.extra_seed != EXTRA_SEED else ""
    if not full:
        flags += f" --families {' '.join(args.families)} --depth-families {' '.join(args.depth_families)}".rstrip()
    drawn = " and ".join(
        f"{k} of seed {seed}" + (", the guard and finetune tables' test problems," if seed == TEST_SEED else "")
        for seed, k in sets
        if k
    )
    where = f"fully observed on {', '.join(args.families)}" + (
        f", from the depth camera on {', '.join(args.depth_families)}" if args.depth_families else ""
    )
    md = f"""## Shipping check: candidates against the shipped checkpoint, paired per problem (issue "The network itself collides less")

Machine: {machine()}. Command: `python benchmarks/bench_ship_check.py {cands} {flags}
--section {args.section}`. {n} fresh problems per family ({drawn}), the same for both checkpoints, the network alone,
the 70-step protocol: {where}. Rates with
95 % Wilson intervals; differences are the candidate's minus the shipped checkpoint's, in points, with a 95 % Wald
interval on the per-problem differences and McNemar's exact two-sided p (only the problems where the two differ
count). Reached: the hand came within 1 cm and 15 degrees of the target, collision or not. Shippable: no row loses
success at p < {ALPHA} (no family x type, no family and neither pool: fully observed, from depth), and at least one pool
gains success or cuts sphere collisions at p < {ALPHA}. Each row is its own test: the more rows, the likelier a chance
loss somewhere, which errs on the side of keeping the shipped checkpoint.

{(chr(10) * 2).join(parts)}
"""
    write_section(args.section, md)
    print(md)


if __name__ == "__main__":
    main()
