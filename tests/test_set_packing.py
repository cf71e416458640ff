"""Spec tests of the route recombination: the best plan made of routes the searches have found."""

from __future__ import annotations

import time

import numpy as np
import pytest

from models.io import read_chao
from models.problem import Instance, Plan, evaluate, route_length, violations
from models.search.set_packing import RoutePool, pack_routes, uav_classes


def _square(num_uavs: int = 2, ranges=None) -> Instance:
    """Six targets: T0-T1 and T2-T3 prize 3 each pair, T4-T5 prize 2 each; prize-only, no payload."""
    ranges = [100.0] * num_uavs if ranges is None else ranges
    return Instance(
        depot=[0.0, 0.0],
        xy=[[1, 0], [2, 0], [0, 1], [0, 2], [-1, 0], [-2, 0]],
        prize=[1.0, 2.0, 1.0, 2.0, 2.0, 2.0],
        demand=[0.0] * 6,
        capacity=[1.0] * num_uavs,
        range=ranges,
        alpha=0.0,
        beta=0.0,
    )


def _later(seconds: float = 5.0) -> float:
    return time.perf_counter() + seconds


def test_routes_of_different_plans_are_joined_when_that_collects_more():
    """The incumbent flies {T1, T2} and {T4, T5} and leaves its third UAV at the depot (prize 7); the
    pool also holds {T0, T1} and {T2, T3}, found by another search, each overlapping {T1, T2}: the
    packing flies those two beside {T4, T5}, prize 10."""
    instance = _square(num_uavs=3)
    pool = RoutePool(instance)
    pool.add(0, (0, 1))
    pool.add(1, (2, 3))
    incumbent = [(1, 2), (4, 5), ()]
    packed = pack_routes(instance, pool, incumbent, _later())
    assert packed is not None
    assert {frozenset(r) for r in packed if r} == {frozenset({0, 1}), frozenset({2, 3}), frozenset({4, 5})}
    plan = Plan(packed)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).prize == 10.0


def test_nothing_is_returned_when_the_incumbent_is_the_best_the_pool_holds():
    """Every route of the pool overlaps the incumbent's and collects less: no plan, the incumbent stands."""
    instance = _square(num_uavs=2)
    pool = RoutePool(instance)
    pool.add(0, (0,))
    pool.add(1, (1, 2))
    assert pack_routes(instance, pool, [(0, 1), (2, 3)], _later()) is None


def test_a_route_is_only_flown_by_a_uav_of_its_class():
    """UAV 0 has the long range, UAV 1 a short one: two long routes found by UAV 0 cannot both be
    flown, so the plan takes one of them and UAV 1 keeps a route of its own class."""
    instance = _square(num_uavs=2, ranges=[100.0, 3.0])
    assert len(set(uav_classes(instance).tolist())) == 2
    pool = RoutePool(instance)
    pool.add(0, (0, 1))  # 3, flown by UAV 0
    pool.add(0, (2, 3))  # 3, flown by UAV 0
    pool.add(1, (4,))  # 2, flown by UAV 1
    packed = pack_routes(instance, pool, [(), ()], _later())
    assert packed is not None
    assert len(packed[0]) == 2 and packed[1] == (4,)
    assert violations(instance, Plan(packed)) == []


def test_identical_uavs_share_their_routes():
    """Two UAVs with the same bases, range and capacity are one class; a third with another range is not."""
    instance = _square(num_uavs=3, ranges=[10.0, 10.0, 5.0])
    classes = uav_classes(instance).tolist()
    assert classes[0] == classes[1] != classes[2]


def test_a_full_pool_drops_its_half_of_lowest_prize():
    """Past ``max_routes`` routes the pool keeps the ones of most prize."""
    instance = _square(num_uavs=1)
    pool = RoutePool(instance, max_routes=3)
    for route in [(0,), (1,), (4,), (0, 1), (4, 5)]:
        pool.add(0, route)
    kept = {s for _, s, _ in pool.columns()}
    assert frozenset({4, 5}) in kept and frozenset({0}) not in kept
    assert len(pool) <= 3
    with pytest.raises(ValueError, match="max_routes"):
        RoutePool(instance, max_routes=0)


def test_pyvrp_fills_the_pool_with_feasible_routes_whose_packing_is_at_least_its_plan(chao_dir):
    """A PyVRP search on Chao p4.3.l (alpha = 0) hands the pool thousands of routes, every one within
    the range; packed, they make a feasible plan with at least the search's prize."""
    from models.planners.pyvrp_planner import PyVRPPlanner

    instance = read_chao(chao_dir / "instances" / "p4.3.l.txt")
    pool = RoutePool(instance)
    plan = PyVRPPlanner(max_iterations=2000).solve(instance, 30.0, 0, pool=pool)
    assert len(pool) > 500
    assert all(set(route) == targets for _, targets, route in pool.columns())
    assert max(route_length(instance, 0, route) for _, _, route in pool.columns()) <= instance.range[0] + 1e-9
    packed = pack_routes(instance, pool, plan.routes, _later(10.0))
    best = plan if packed is None else Plan(packed)
    assert violations(instance, best) == []
    assert evaluate(instance, best).prize >= evaluate(instance, plan).prize


def test_real_valued_prizes_are_packed_in_their_own_units():
    """Prizes that are not integers (0.3 and 0.45) are scaled for CP-SAT and the plan scored in real prizes."""
    instance = _square(num_uavs=1)
    instance = Instance(
        depot=instance.depot,
        xy=instance.xy,
        prize=np.array([0.3, 0.3, 0.45, 0.0, 0.0, 0.0]),
        demand=instance.demand,
        capacity=instance.capacity,
        range=instance.range,
        alpha=0.0,
        beta=0.0,
    )
    pool = RoutePool(instance)
    pool.add(0, (0, 1))
    packed = pack_routes(instance, pool, [(2,)], _later())
    assert packed == ((0, 1),)
