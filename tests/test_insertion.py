"""``insertion``: greedy cheapest insertion by the gain in J, always feasible, on ``instance.metric``."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from test_planners import small_instances

from models.planners import get_planner, planner_spec, served_planners
from models.problem import Instance, evaluate, violations


def line_of_three(range_: float = 4.5) -> Instance:
    """Depot (0, 0), one UAV; A (1, 0) and B (2, 0) of prize 1, C (0, 5) of prize 0.1, alpha 0.1.

    Gains from the empty route: A 1 - 0.1 * 2 = 0.8, B 1 - 0.1 * 4 = 0.6, C 0.1 - 0.1 * 10 = -0.9;
    after A, B adds 2 either side of it (0 -> B -> A -> 0 or 0 -> A -> B -> 0, length 4).
    """
    return Instance(
        depot=np.zeros(2),
        xy=np.array([[1.0, 0.0], [2.0, 0.0], [0.0, 5.0]]),
        prize=np.array([1.0, 1.0, 0.1]),
        demand=np.zeros(3),
        capacity=np.array([1.0]),
        range=np.array([range_]),
        alpha=0.1,
        beta=0.0,
    )


def test_profitable_targets_are_inserted_and_a_losing_one_is_left_out():
    """A and B raise J and fit the range (4 <= 4.5): both flown, J = 2 - 0.1 * 4 = 1.6; C would lower J."""
    instance = line_of_three()
    plan = get_planner("insertion").solve(instance, 1.0, seed=0)
    assert sorted(plan.routes[0]) == [0, 1]
    assert evaluate(instance, plan).objective == pytest.approx(1.6)


def test_an_insertion_beyond_the_range_is_not_made():
    """With range 3.5, A (trip 2) fits but A and B together (4) do not, nor B alone after A: J = 0.8."""
    plan = get_planner("insertion").solve(line_of_three(range_=3.5), 1.0, seed=0)
    assert plan.routes == ((0,),)


def test_the_balance_term_splits_the_load():
    """Two UAVs of capacity 1, two targets of demand 0.5 at the depot's side, alpha 0, beta 1.

    A goes to UAV 0 (ties go to the first UAV): usage (0.5, 0), Psi 0.0625. Then B to UAV 0 gives
    usage (1, 0), Psi 0.25 (gain 1 - 0.1875), to UAV 1 usage (0.5, 0.5), Psi 0 (gain 1 + 0.0625).
    """
    instance = Instance(
        depot=np.zeros(2),
        xy=np.array([[1.0, 0.0], [1.0, 0.01]]),
        prize=np.ones(2),
        demand=np.full(2, 0.5),
        capacity=np.ones(2),
        range=np.full(2, 10.0),
        alpha=0.0,
        beta=1.0,
    )
    assert get_planner("insertion").solve(instance, 1.0, seed=0).routes == ((0,), (1,))


def test_it_plans_on_the_distance_matrix():
    """A target 1 away in a straight line but 10 away by ``dist_matrix`` (a zone between) is out of
    a range of 5 and stays unserved; the other target, 1 away both ways, is flown."""
    instance = Instance(
        depot=np.zeros(2),
        xy=np.array([[1.0, 0.0], [0.0, 1.0]]),
        prize=np.ones(2),
        demand=np.zeros(2),
        capacity=np.ones(1),
        range=np.full(1, 5.0),
        alpha=0.01,
    )
    d = instance.dist.copy()  # nodes: targets 0, 1; start base 2; end base 3
    for base in (2, 3):
        d[0, base] = d[base, 0] = 10.0
    plan = get_planner("insertion").solve(instance.replace(dist_matrix=d), 1.0, seed=0)
    assert plan.routes == ((1,),)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(instance=small_instances())
def test_plans_are_feasible_and_never_lower_than_the_empty_plan(instance):
    """On any instance the plan breaks no constraint, every step raised J (so J >= 0, the empty
    plan's), and the same instance gives the same plan."""
    planner = get_planner("insertion")
    plan = planner.solve(instance, 1.0, seed=1)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).objective >= -1e-9
    assert planner.solve(instance, 1.0, seed=2).routes == plan.routes


def test_it_is_registered_and_served():
    """``insertion`` needs no learned model, plans on the instance's distances (around no-fly zones
    too) and the service offers it."""
    spec = planner_spec("insertion")
    assert (spec.needs, spec.fallback, spec.reads_dist) == ((), None, True)
    assert "insertion" in served_planners()
