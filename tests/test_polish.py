"""Route polishing: each move does what it says, and the polished plan is never infeasible or worse."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.problem import Instance, Plan, evaluate, violations
from models.repair import repair_routes
from models.search.moves import PolishState, insert, or_opt, relocate, remove, swap, two_opt
from models.search.polish import polish_plan


def square(**changes) -> Instance:
    """Depot (0, 0); targets on the unit square T0 (0, 1), T1 (1, 1), T2 (1, 0); prizes 1; one UAV, range 10."""
    base = {
        "depot": [0.0, 0.0],
        "xy": [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0]],
        "prize": [1.0, 1.0, 1.0],
        "demand": [0.1, 0.1, 0.1],
        "capacity": [1.0],
        "range": [10.0],
        "alpha": 0.1,
        "beta": 0.0,
        "name": "square",
    }
    return Instance(**(base | changes))


def test_two_opt_uncrosses_a_route():
    """Tour T1, T0, T2 crosses itself (length sqrt2 + 1 + sqrt2 + 1); reversing T1..T0 gives the square, 4."""
    inst = square()
    state = PolishState.of(inst, [[1, 0, 2]])
    assert state.length[0] == pytest.approx(2 + 2 * np.sqrt(2))
    assert two_opt(state)
    assert state.routes[0] in ([0, 1, 2], [2, 1, 0]) and state.length[0] == pytest.approx(4.0)
    assert not two_opt(state)  # the square is 2-optimal


def test_or_opt_moves_a_target_to_its_cheap_place():
    """Route T0, T2, T1 (length 1 + sqrt2 + 1 + sqrt2); moving T1 between T0 and T2 gives length 4."""
    state = PolishState.of(square(), [[0, 2, 1]])
    assert or_opt(state)
    assert state.length[0] == pytest.approx(4.0)


def test_insert_adds_a_target_that_fits_and_pays():
    """T1 is off the route T0, T2; it fits (range 10) and brings 1 - 0.1 * (4 - (2 + sqrt2)) > 0: inserted."""
    state = PolishState.of(square(), [[0, 2]])
    assert insert(state)
    assert sorted(state.routes[0]) == [0, 1, 2] and state.length[0] == pytest.approx(4.0)


def test_insert_respects_range_and_capacity():
    """With range 3.5 the full square (4) does not fit; with capacity 0.25 the third target does not."""
    for inst in (square(range=[3.5]), square(capacity=[0.25])):
        state = PolishState.of(inst, [[0, 2]])
        assert not insert(state)
        assert state.routes[0] == [0, 2]


def test_remove_drops_a_target_that_costs_more_than_it_brings():
    """T1 of prize 0.05 costs 0.1 * (4 - (2 + sqrt2)) = 0.0586 of length: dropped."""
    state = PolishState.of(square(prize=[1.0, 0.05, 1.0]), [[0, 1, 2]])
    assert remove(state)
    assert state.routes[0] == [0, 2]


def test_swap_replaces_a_cheap_target_when_the_uav_is_full():
    """Capacity 0.2 holds two targets; T1 (prize 0.2) on the route gives way to T2 (prize 1)."""
    inst = square(prize=[1.0, 0.2, 1.0], capacity=[0.2])
    state = PolishState.of(inst, [[0, 1]])
    assert not insert(state)  # full
    assert swap(state)
    assert sorted(state.routes[0]) == [0, 2]


def test_the_balance_term_can_refuse_an_insertion():
    """Two UAVs at usage 0.5 each; one more target (prize 0.01, q 0.5) raises Psi by 0.0625: with beta 1 it
    costs more than it brings and stays out, with beta 0 it goes in."""
    pair = {
        "depot": [0.0, 0.0],
        "xy": [[0.1, 0.0], [0.0, 0.1], [0.05, 0.05]],
        "prize": [1.0, 1.0, 0.01],
        "demand": [0.5, 0.5, 0.5],
        "capacity": [1.0, 1.0],
        "range": [5.0, 5.0],
        "alpha": 0.001,
    }
    balanced = Plan(((0,), (1,)))
    assert polish_plan(Instance(**pair, beta=1.0), balanced, max_rounds=3).routes == ((0,), (1,))
    served = polish_plan(Instance(**pair, beta=0.0), balanced, max_rounds=3)
    assert sorted(t for route in served.routes for t in route) == [0, 1, 2]


def _pair_of_uavs(**changes) -> Instance:
    """Two UAVs at the depot (0, 0); four targets of demand 0.2 at distance 0.1 around it; capacities 1."""
    base = {
        "depot": [0.0, 0.0],
        "xy": [[0.1, 0.0], [0.0, 0.1], [-0.1, 0.0], [0.0, -0.1]],
        "prize": [1.0, 1.0, 1.0, 1.0],
        "demand": [0.2, 0.2, 0.2, 0.2],
        "capacity": [1.0, 1.0],
        "range": [5.0, 5.0],
        "alpha": 0.0,
        "beta": 1.0,
    }
    return Instance(**(base | changes))


def test_relocate_evens_out_the_loads_for_the_balance_term():
    """UAV 0 carries all four targets (usage 0.8), UAV 1 none: Psi = 0.16. Moving targets over until
    each carries two gives Psi = 0 (alpha 0: the length is free); the same targets stay served."""
    inst = _pair_of_uavs()
    state = PolishState.of(inst, [[0, 1, 2, 3], []])
    before = state.objective()
    while relocate(state):
        pass
    assert sorted(t for r in state.routes for t in r) == [0, 1, 2, 3]
    assert [len(r) for r in state.routes] == [2, 2]
    assert state.objective() == pytest.approx(before + 0.16)
    assert violations(inst, Plan(tuple(map(tuple, state.routes)))) == []


def test_relocate_keeps_the_range_and_pays_for_length():
    """UAV 1 with range 0.15 cannot reach any target (0.2 there and back): nothing moves. With alpha 10
    the move's length (0.2 more for UAV 1's trip) costs more than the balance it brings: nothing moves."""
    for inst in (_pair_of_uavs(range=[5.0, 0.15]), _pair_of_uavs(alpha=10.0)):
        state = PolishState.of(inst, [[0, 1, 2, 3], []])
        assert not relocate(state)
        assert state.routes == [[0, 1, 2, 3], []]


def test_same_seed_and_round_count_give_the_same_plan():
    """With a fixed number of perturbations (and time to spare) the result depends only on the seed."""
    inst = _instance(np.random.default_rng(4), 12, 2)
    plan = Plan(repair_routes(inst, [list(range(0, 12, 2)), list(range(1, 12, 2))]))
    one = polish_plan(inst, plan, time_limit=30, seed=3, max_rounds=20)
    assert polish_plan(inst, plan, time_limit=30, seed=3, max_rounds=20).routes == one.routes


@pytest.mark.parametrize(
    ("defect", "plan", "kwargs", "message"),
    [
        ("TimeLimitZero", Plan(((0,),)), {"time_limit": 0.0}, "time_limit must be positive"),
        ("RoundsNegative", Plan(((0,),)), {"max_rounds": -1}, "max_rounds must be >= 0"),
        ("OverRange", Plan(((0, 1, 2),)), {}, "needs a feasible plan: UAV 0 flies"),
        ("TargetTwice", Plan(((0, 0),)), {}, "needs a feasible plan: target 0 is served twice"),
    ],
)
def test_bad_input_is_rejected_by_name(defect, plan, kwargs, message):
    """A non-positive time limit, negative rounds or an infeasible plan raise ValueError saying so."""
    with pytest.raises(ValueError, match=message):
        polish_plan(square(range=[3.0]), plan, **kwargs)


def _instance(rng: np.random.Generator, n: int, k: int, matrix: bool = False, beta: float = 0.1) -> Instance:
    """A random mission: n targets and k UAVs in the unit square, tight ranges and capacities."""
    xy = rng.uniform(0, 1, (n, 2))
    inst = Instance(
        depot=[0.5, 0.5],
        xy=xy,
        prize=rng.uniform(0.0, 1.5, n),
        demand=rng.uniform(0.0, 0.3, n),
        capacity=np.where(rng.random(k) < 0.2, np.inf, rng.uniform(0.3, 1.0, k)),
        range=rng.uniform(0.5, 2.5, k),
        end=rng.uniform(0, 1, (k, 2)),
        alpha=float(rng.choice([0.0, 0.01, 0.5])),
        beta=beta,
    )
    if matrix:  # a non-Euclidean, asymmetric matrix: the deltas may mislead, the checks must not
        size = n + 2 * k
        return inst.replace(dist_matrix=inst.dist * rng.uniform(0.8, 1.6, (size, size)))
    return inst


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 14),
    k=st.integers(1, 3),
    matrix=st.booleans(),
    beta=st.sampled_from([0.0, 0.1, 5.0]),
)
def test_polishing_never_makes_a_plan_infeasible_or_worse(seed, n, k, matrix, beta):
    """For any mission and any feasible plan, the polished plan is feasible and its J (Eq. (1)) is >= before."""
    rng = np.random.default_rng(seed)
    inst = _instance(rng, n, k, matrix, beta)
    owner = rng.integers(-1, k, n)  # -1: unserved
    routes = [list(rng.permutation(np.flatnonzero(owner == uav))) for uav in range(k)]
    plan = Plan(repair_routes(inst, routes))
    assert violations(inst, plan) == []
    polished = polish_plan(inst, plan, time_limit=30, seed=seed % 7, max_rounds=5)
    assert violations(inst, polished) == []
    assert evaluate(inst, polished).objective >= evaluate(inst, plan).objective - 1e-12


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 14), k=st.integers(1, 3), matrix=st.booleans())
def test_every_move_keeps_routes_feasible_and_never_lowers_the_objective(seed, n, k, matrix):
    """Each move on its own (without the final check of polish_plan) keeps the plan feasible and J >= before."""
    rng = np.random.default_rng(seed)
    inst = _instance(rng, n, k, matrix, beta=float(rng.choice([0.0, 0.1, 5.0])))
    owner = rng.integers(-1, k, n)
    state = PolishState.of(
        inst, repair_routes(inst, [list(rng.permutation(np.flatnonzero(owner == u))) for u in range(k)])
    )
    for move in (two_opt, or_opt, insert, swap, remove, relocate) * 3:
        before = evaluate(inst, Plan(tuple(map(tuple, state.routes)))).objective
        move(state)
        after = Plan(tuple(map(tuple, state.routes)))
        assert violations(inst, after) == []
        assert evaluate(inst, after).objective >= before - 1e-12
        assert state.objective() == pytest.approx(evaluate(inst, after).objective)
