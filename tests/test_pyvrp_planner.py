"""Spec tests of the joint PyVRP planner."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from models.generate import GeneratorConfig, generate_set
from models.io import read_chao
from models.planners.pyvrp_planner import PyVRPPlanner
from models.problem import Instance, Plan, evaluate, violations

CHAO = Path(__file__).resolve().parents[1] / "benchmarks" / "top_chao" / "instances"


def two_ranges() -> Instance:
    """Two UAVs at the depot (0, 0), ranges 2.5 and 4.5, and three targets.

    T0 (1, 0) prize 1 needs a round trip of 2; T1 (0, 2) prize 3 needs 4;
    T2 (-3, 0) prize 10 needs 6, beyond both ranges. UAV 0 can fly T0 only;
    UAV 1 can fly T0 or T1 but not both (1 + sqrt(5) + 2 = 5.24 > 4.5).
    Optimum: UAV 0 -> T0, UAV 1 -> T1: prize 4, distance 6, J = 4 - 0.01 * 6 = 3.94.
    """
    return Instance(
        depot=[0, 0],
        xy=[[1, 0], [0, 2], [-3, 0]],
        prize=[1, 3, 10],
        demand=[0, 0, 0],
        capacity=[math.inf, math.inf],
        range=[2.5, 4.5],
        alpha=0.01,
        beta=0.0,
        name="two_ranges",
    )


def capacity_binds() -> Instance:
    """One UAV of capacity 1 and ample range; T0 (1, 0) prize 1 and T1 (-1, 0) prize 2, each of demand 0.6.

    Only one target fits the payload; T1 is worth more: J = 2 - 0.01 * 2 = 1.98.
    """
    return Instance(
        depot=[0, 0],
        xy=[[1, 0], [-1, 0]],
        prize=[1, 2],
        demand=[0.6, 0.6],
        capacity=[1.0],
        range=[10.0],
        alpha=0.01,
        beta=0.0,
        name="capacity_binds",
    )


def test_two_uavs_of_different_range_take_the_optimum():
    """Each UAV takes the target only its range allows, and the far target stays unserved."""
    instance = two_ranges()
    plan = PyVRPPlanner(max_iterations=200).solve(instance, time_limit=2.0, seed=0)
    assert plan.routes == ((0,), (1,))
    ev = evaluate(instance, plan)
    assert ev.prize == 4.0
    assert ev.objective == pytest.approx(3.94)
    assert plan.planner == "pyvrp"


def test_capacity_limits_the_payload():
    """A UAV carries no more than its capacity and picks the better target."""
    instance = capacity_binds()
    plan = PyVRPPlanner(max_iterations=200).solve(instance, time_limit=2.0, seed=0)
    assert plan.routes == ((1,),)
    assert evaluate(instance, plan).objective == pytest.approx(1.98)


@pytest.mark.slow
def test_generated_plans_are_feasible_and_serve_most_targets():
    """On generated N=80, K=6 instances the plan is feasible and earns most of the prize."""
    for instance in generate_set(GeneratorConfig(num_targets=80, num_uavs=6), 2):
        plan = PyVRPPlanner().solve(instance, time_limit=1.0, seed=0)
        assert violations(instance, plan) == []
        assert evaluate(instance, plan).prize >= 0.8 * instance.prize.sum()


@pytest.mark.slow
def test_chao_instance_with_separate_start_and_end_is_solved():
    """On Chao p4.2.a (start != end, no capacities) the plan is feasible and within 5% of the BKS 206."""
    instance = read_chao(CHAO / "p4.2.a.txt")
    plan = PyVRPPlanner().solve(instance, time_limit=1.0, seed=0)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).prize >= 0.95 * 206


def test_same_seed_gives_the_same_plan_when_iterations_bind():
    """With max_iterations binding before the clock, the same seed gives the same plan."""
    instance = generate_set(GeneratorConfig(num_targets=50, num_uavs=4), 1)[0]
    planner = PyVRPPlanner(max_iterations=300)
    first = planner.solve(instance, time_limit=20.0, seed=7)
    second = planner.solve(instance, time_limit=20.0, seed=7)
    assert first.wall_s < 10.0  # the iteration limit, not the clock, stopped the search
    assert first.routes == second.routes


@pytest.mark.slow
@pytest.mark.parametrize("time_limit", [0.3, 1.0])
def test_returns_within_the_time_limit(time_limit):
    """The planner returns within time_limit + 0.5 s on a 300-target instance, set-up included."""
    instance = generate_set(GeneratorConfig(num_targets=300, num_uavs=6), 1)[0]
    start = time.perf_counter()
    plan = PyVRPPlanner().solve(instance, time_limit=time_limit, seed=0)
    assert time.perf_counter() - start <= time_limit + 0.5
    assert violations(instance, plan) == []


def test_no_targets_gives_the_empty_plan():
    """An instance without targets gives the plan that flies nowhere."""
    instance = two_ranges().replace(xy=np.zeros((0, 2)), prize=[], demand=[])
    assert PyVRPPlanner().solve(instance, time_limit=1.0, seed=0).routes == Plan.empty(instance).routes


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_iterations", -1),
        ("distance_scale", 0.0),
        ("distance_scale", -1e5),
        ("distance_scale", math.inf),
        ("max_perturbations", 0),
    ],
)
def test_invalid_parameters_are_rejected(field, value):
    """Negative iteration limits, non-positive or infinite scales and perturbations of no client raise ValueError."""
    with pytest.raises(ValueError, match=field):
        PyVRPPlanner(**{field: value})


def test_a_route_beyond_its_range_is_repaired_by_dropping_targets():
    """The fallback repair drops targets from a too-long route until it fits the range.

    UAV 1 flying T0 then T1 covers 1 + sqrt(5) + 2 = 5.24 > 4.5; dropping T0 saves
    1.24 per unit of prize, dropping T1 saves 3.24 / 3 = 1.08, so T0 goes and (T1,) fits.
    """
    from models.repair import repair_routes

    instance = two_ranges()
    assert repair_routes(instance, ((), (0, 1))) == ((), (1,))


def test_the_floor_check_gives_its_verdict_once_halfway():
    """The check asks, at its iteration, whether the best cost is below the floor's: a run that is
    not has collapsed and stops; one that is goes on to its own stop, and is not asked again."""
    from models.planners.pyvrp_planner import _FloorCheck

    never = lambda best_cost: False  # noqa: E731
    check = _FloorCheck(never, floor_cost=50, check_time=float("inf"), check_iteration=3)
    assert [check(80), check(80)] == [False, False] and check.collapsed is None
    assert check(50) is True and check.collapsed is True  # no better than the floor at the check
    check = _FloorCheck(never, floor_cost=50, check_time=float("inf"), check_iteration=3)
    assert [check(80), check(80), check(49), check(90)] == [False] * 4 and check.collapsed is False


def test_a_search_that_cannot_beat_its_floor_stops_halfway_with_a_feasible_plan(monkeypatch):
    """With a floor no solution beats, the search stops at half of its iterations and returns its
    best plan so far, feasible; with the empty plan as floor it runs on."""
    from models.planners import pyvrp_planner

    calls = []

    class Recorded(pyvrp_planner._FloorCheck):
        def __call__(self, best_cost):
            stop = super().__call__(best_cost)
            calls.append(self.collapsed)
            return stop

    monkeypatch.setattr(pyvrp_planner, "_FloorCheck", Recorded)
    instance = generate_set(GeneratorConfig(num_targets=40, num_uavs=3), 1)[0]
    planner = PyVRPPlanner(max_iterations=200)
    monkeypatch.setattr(pyvrp_planner, "_cost", lambda *_: -(2**62))  # nothing is cheaper
    plan = planner.solve(instance, 60.0, 0, floor=Plan.empty(instance))
    assert len(calls) == 100 and calls[-1] is True
    assert not violations(instance, plan) and any(plan.routes)
    monkeypatch.undo()
    monkeypatch.setattr(pyvrp_planner, "_FloorCheck", Recorded)
    calls.clear()
    planner.solve(instance, 60.0, 0, floor=Plan.empty(instance))
    assert calls[-1] is False and len(calls) > 100
