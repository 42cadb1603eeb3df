"""The shipping check's statistics (benchmarks/bench_ship_check.py): paired per problem, McNemar's exact test, and
the rule that decides whether a fine-tuned checkpoint replaces the shipped one."""

import pytest

from benchmarks.bench_ship_check import TYPES, _diff, compare, paired, verdict


def _eps(successes: list[bool], family: str = "cubby", problem_type: str = "neutral-goal") -> list[dict]:
    return [
        {"family": family, "problem_type": problem_type, "success": s, "sphere_collision": not s} for s in successes
    ]


def test_only_the_problems_where_the_two_differ_count():
    # 40 problems both solve, 50 neither: they move no test; 10 the candidate gains, none it loses.
    base = _eps([True] * 40 + [False] * 50 + [False] * 10)
    cand = _eps([True] * 40 + [False] * 50 + [True] * 10)
    c = paired(base, cand, "success")
    assert c["n"] == 100 and c["diff"] == pytest.approx(10.0)
    assert c["p"] == pytest.approx(2 * 0.5**10)  # exact two-sided binomial on 10 discordant pairs, all one way
    assert 0 < c["lo"] < 10 < c["hi"]
    # The same ten points, made of 20 gained and 10 lost: too few one way to tell from chance.
    mixed = _eps([True] * 30 + [False] * 10 + [True] * 20 + [False] * 40)
    c = paired(base, mixed, "success")
    assert c["diff"] == pytest.approx(10.0) and c["p"] > 0.05


def test_pairs_must_be_of_the_same_problems():
    with pytest.raises(ValueError, match="same problems"):
        paired(_eps([True]), _eps([True], problem_type="task-oriented"), "success")
    with pytest.raises(ValueError, match="same problems"):
        paired(_eps([True, False]), _eps([True]), "success")


def test_a_candidate_that_loses_one_type_is_not_shipped_however_much_it_gains_elsewhere():
    gains = (_eps([False] * 30), _eps([True] * 30))
    loses = (_eps([True] * 30, problem_type="task-oriented"), _eps([False] * 30, problem_type="task-oriented"))
    pool = (gains[0] + loses[0], gains[1] + loses[1])
    ok, why = verdict({"cubby, neutral-goal": gains, "cubby, task-oriented": loses}, {"all": pool})
    assert not ok and any("task-oriented" in w for w in why)
    ok, why = verdict({"cubby, neutral-goal": gains}, {"all": gains})
    assert ok and "success" in why[0]
    same = (_eps([True, False] * 20), _eps([True, False] * 20))
    ok, why = verdict({"cubby, neutral-goal": same}, {"all": same})
    assert not ok and "no pool" in why[0]


def test_a_family_that_loses_a_little_on_every_type_is_not_shipped():
    # Four of ten problems lost on each dresser type: no type alone is significant (p = 0.125), the family is
    # (p = 5e-4); cubby's gains keep the pool from losing.
    shipped = sum((_eps([True] * 10, "dresser", t) for t in TYPES), [])
    cand = sum((_eps([True] * 6 + [False] * 4, "dresser", t) for t in TYPES), [])
    plan = [("cubby", "scene"), ("dresser", "scene")]
    ok, why, table = compare(
        plan,
        {("cubby", "scene"): sum((_eps([False] * 10, "cubby", t) for t in TYPES), []), ("dresser", "scene"): shipped},
        {("cubby", "scene"): sum((_eps([True] * 10, "cubby", t) for t in TYPES), []), ("dresser", "scene"): cand},
    )
    assert all(paired(_eps([True] * 10), _eps([True] * 6 + [False] * 4), "success")["p"] > 0.05 for _ in TYPES)
    assert not ok and why == [f"loses success on dresser: {_diff(paired(shipped, cand, 'success'))}"]
    assert "| **dresser** |" in table
