"""Spec tests of the ALNS router (one UAV's prize-collecting route)."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from models.generate import GeneratorConfig, generate_set
from models.planners.alns_router import ALNSRouter
from models.problem import Instance, Plan, route_length, violations


def _plan_for(instance: Instance, uav: int, route: tuple[int, ...]) -> Plan:
    """The plan flying ``route`` on UAV ``uav`` and nothing on the others."""
    return Plan(tuple(route if k == uav else () for k in range(instance.num_uavs)))


@pytest.fixture
def greedy_trap() -> Instance:
    """Three targets where the best first pick of a greedy ratio rule is wrong.

    Start base s = (0, 0), end base e = (3, 0), range 5.1, alpha 0.01.
    A = (1, 0) p 1.5, B = (2, 0) p 1.5 lie on the way; C = (1, 2) p 2.8 is off it.
    - (A, B): length 1 + 1 + 1 = 3, objective 3 - 0.03 = 2.97 (optimal);
      (B, A) is 2 + 1 + 2 = 5 long, so the order is unique.
    - (C,): length sqrt(5) + sqrt(8) = 5.064 <= 5.1, objective 2.8 - 0.0506 = 2.749.
    - C with A or B: at least 1 + 2 + sqrt(8) = 5.83 > 5.1, infeasible.
    On the empty route the ratios are A, B: 1.5 / 3 = 0.5 and C: 2.8 / 5.064 = 0.553,
    so greedy construction starts with C and gets stuck; the search must find (A, B).
    """
    return Instance(
        depot=[0.0, 0.0],
        xy=[[1.0, 0.0], [2.0, 0.0], [1.0, 2.0]],
        prize=[1.5, 1.5, 2.8],
        demand=[0.1, 0.1, 0.1],
        capacity=[np.inf],
        range=[5.1],
        start=[[0.0, 0.0]],
        end=[[3.0, 0.0]],
        alpha=0.01,
    )


def test_finds_the_optimal_route_of_the_greedy_trap(greedy_trap):
    """The router finds the hand-derived optimum (A, B) = (0, 1)."""
    route = ALNSRouter(max_iterations=200).route(greedy_trap, 0, np.arange(3), time_limit=5.0, seed=0)
    assert route == (0, 1)
    assert route_length(greedy_trap, 0, route) == pytest.approx(3.0)


def test_prize_only_ties_go_to_the_shorter_route():
    """With alpha 0, of two routes with equal prize the shorter one is returned.

    Base (0, 0), range 6.5: A = (1, 0) alone is 2 long, B = (0, 3) alone 6 long, both
    together at least 1 + sqrt(10) + 3 = 7.16 > 6.5; both have prize 1, so (A,) wins.
    """
    instance = Instance(
        depot=[0.0, 0.0], xy=[[1.0, 0.0], [0.0, 3.0]], prize=[1.0, 1.0], demand=[0.0, 0.0],
        capacity=[np.inf], range=[6.5], alpha=0.0,
    )  # fmt: skip
    assert ALNSRouter(max_iterations=100).route(instance, 0, np.arange(2), 5.0, seed=0) == (0,)


@pytest.mark.parametrize("num_targets", [40, 60, 80])
def test_route_is_feasible_under_a_tight_range(num_targets):
    """On generated instances with a tight range the route is feasible and uses only candidates."""
    config = GeneratorConfig(num_targets=num_targets, num_uavs=2, range=(0.8, 1.0))
    instance = generate_set(config, count=1)[0]
    candidates = np.random.default_rng(num_targets).choice(num_targets, size=num_targets * 3 // 4, replace=False)
    route = ALNSRouter(max_iterations=300).route(instance, 1, candidates, time_limit=5.0, seed=1)
    assert route, "a tight range still leaves room for some targets"
    assert violations(instance, _plan_for(instance, 1, route)) == []
    assert set(route) <= set(candidates.tolist())
    assert len(set(route)) == len(route)


def test_respects_a_binding_capacity_and_fills_it():
    """With a small capacity and an ample range, the load fits and no skipped candidate would still fit."""
    config = GeneratorConfig(num_targets=50, num_uavs=1, capacity=(0.3, 0.4), range=(20.0, 20.0))
    instance = generate_set(config, count=1)[0]
    route = ALNSRouter(max_iterations=300).route(instance, 0, np.arange(50), time_limit=5.0, seed=0)
    load = instance.demand[list(route)].sum()
    assert load <= instance.capacity[0]
    skipped = np.setdiff1d(np.arange(50), route)
    assert (load + instance.demand[skipped] > instance.capacity[0]).all()
    assert violations(instance, _plan_for(instance, 0, route)) == []


def test_same_seed_gives_the_same_route_when_iterations_bind():
    """With the iteration cap binding (200 iterations, 30 s), one seed gives one route."""
    instance = generate_set(GeneratorConfig(num_targets=60, num_uavs=2), count=1)[0]
    router = ALNSRouter(max_iterations=200)
    routes = {router.route(instance, 0, np.arange(60), time_limit=30.0, seed=7) for _ in range(2)}
    assert len(routes) == 1


@pytest.mark.parametrize("time_limit", [0.05, 0.2])
def test_returns_within_the_time_limit_on_300_candidates(time_limit):
    """With the clock binding on 300 candidates the router returns within time_limit + 0.2 s."""
    instance = generate_set(GeneratorConfig(num_targets=300, num_uavs=3), count=1)[0]
    router = ALNSRouter(max_iterations=10**9)
    start = time.perf_counter()
    route = router.route(instance, 2, np.arange(300), time_limit=time_limit, seed=0)
    assert time.perf_counter() - start < time_limit + 0.2
    assert violations(instance, _plan_for(instance, 2, route)) == []


def test_no_candidates_give_the_empty_route():
    """An empty candidate set gives the empty route ()."""
    instance = generate_set(GeneratorConfig(num_targets=10, num_uavs=2), count=1)[0]
    assert ALNSRouter().route(instance, 0, np.array([], dtype=int), time_limit=1.0, seed=0) == ()


def test_unreachable_candidates_give_the_empty_route(greedy_trap):
    """When no candidate fits the range on its own, the UAV stays on the ground."""
    short = greedy_trap.replace(range=np.array([2.9]))  # every single visit is >= 3 long
    assert ALNSRouter().route(short, 0, np.arange(3), time_limit=1.0, seed=0) == ()


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("max_iterations", 0, "max_iterations must be positive."),
        ("destroy_fraction", 0.0, "destroy_fraction must be in (0, 1]."),
        ("noise", 1.5, "noise must be in [0, 1]."),
        ("start_threshold", -1.0, "start_threshold must be >= 0."),
    ],
)
def test_invalid_parameters_are_rejected(field, value, message):
    """Each tunable out of its range raises ValueError naming it."""
    with pytest.raises(ValueError, match=re.escape(message)):
        ALNSRouter(**{field: value})
