"""Spec tests for models.bench.top_bound: a proven upper bound on the prize of prize-only missions."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from app.cli import main
from models.bench.top_bound import prize_upper_bound
from models.io import read_chao
from models.problem import Instance


def _brute_force(instance: Instance) -> float:
    """The optimum of a one-UAV prize-only instance by trying every ordered subset of targets."""
    start, end, limit = instance.start[0], instance.end[0], instance.range[0]
    best = 0.0
    for size in range(1, instance.num_targets + 1):
        for order in itertools.permutations(range(instance.num_targets), size):
            stops = np.vstack([start, instance.xy[list(order)], end])
            if np.hypot(*np.diff(stops, axis=0).T).sum() <= limit + 1e-9:
                best = max(best, float(instance.prize[list(order)].sum()))
    return best


def _small(seed: int, uavs: int = 1) -> Instance:
    rng = np.random.default_rng(seed)
    n = 6
    return Instance(
        depot=[0.5, 0.5],
        xy=rng.random((n, 2)),
        prize=rng.integers(1, 10, n).astype(float),
        demand=np.zeros(n),
        capacity=np.full(uavs, math.inf),
        range=np.full(uavs, 1.6),
        alpha=0.0,
        beta=0.0,
        name=f"small{seed}",
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_optimum_of_a_small_instance_is_found_and_proved(seed):
    instance = _small(seed)
    result = prize_upper_bound(instance, time_limit=30, workers=1)
    assert result.proved_optimal
    assert result.bound == result.best == _brute_force(instance)


def test_a_payload_limit_lowers_the_bound():
    free = _small(0)
    heavy = free.replace(demand=np.ones(free.num_targets), capacity=np.array([2.0]))
    unbounded = prize_upper_bound(free, time_limit=30, workers=1)
    bounded = prize_upper_bound(heavy, time_limit=30, workers=1)
    assert bounded.proved_optimal
    assert bounded.bound <= sorted(free.prize)[-1] + sorted(free.prize)[-2]
    assert bounded.bound < unbounded.bound


def test_chao_p2_3_h_cannot_reach_its_reference_value(chao_dir):
    """bks.csv gives 170 for p2.3.h; no plan collects more than 165 (suspect.csv names the row)."""
    result = prize_upper_bound(read_chao(chao_dir / "instances" / "p2.3.h.txt"), time_limit=60, workers=1)
    assert result.converged
    assert result.bound == 165
    assert result.best <= result.bound


def test_a_plan_given_is_a_lower_value_and_leaves_the_bound(chao_dir):
    """With a plan of 165 among the routes, the optimum of p2.3.h is proved: 165."""
    from models.planners import get_planner

    instance = read_chao(chao_dir / "instances" / "p2.3.h.txt")
    plan = get_planner("pyvrp").solve(instance, 2.0, 0)
    result = prize_upper_bound(instance, time_limit=60, workers=1, routes=plan.routes)
    assert result.bound == 165
    assert result.best >= instance.prize[[i for r in plan.routes for i in r]].sum()
    assert result.proved_optimal == (result.best == 165)


def test_only_prize_only_missions_have_the_model():
    with pytest.raises(ValueError, match="prize-only"):
        prize_upper_bound(_small(0).replace(alpha=0.01), time_limit=1)


def test_cli_bound_table(tmp_path):
    table = tmp_path / "bound.md"
    argv = ["bench", "bound", "--chao", "p2.3.h,p2.2.a", "--time-limit", "60", "--warm-start", "pyvrp@2"]
    assert main([*argv, "--markdown", str(table)]) == 0
    text = table.read_text()
    assert "| p2.3.h | 170 | 165 | " in text
    assert "reference above the bound: no plan reaches it" in text
    assert "| p2.2.a | 90 | 90 | 90 | OPTIMAL |" in text
    assert "reference is the optimum" in text


def test_cli_bound_rejects_an_unknown_warm_start_planner(capsys):
    assert main(["bench", "bound", "--chao", "p2.2.a", "--warm-start", "nope@1"]) == 2


def test_the_bound_is_a_multiple_of_the_prizes_common_divisor(chao_dir):
    """p1.3.h's prizes are multiples of 5 and its relaxation gives 72: no plan collects more than 70
    (bks.csv: 75), and a plan of 70 exists (the Chao table's planners reach it)."""
    result = prize_upper_bound(read_chao(chao_dir / "instances" / "p1.3.h.txt"), time_limit=60, workers=1)
    assert result.converged
    assert result.bound == 70
