"""The problem model: objective terms (Eq. 1-2) and every constraint (Eq. 5-7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.problem import TOLERANCE, Instance, Plan, evaluate, route_length, violations


def test_objective_of_line3_by_hand(line3):
    """J = prize - alpha * distance - beta * population variance of usage."""
    # UAV 0 flies 0 -> T0 -> T1 -> 0: 1 + 1 + 2 = 4, load 1.0, usage 1.0.
    # UAV 1 flies 0 -> T2 -> 0: 1 + 1 = 2, load 1.0, usage 0.5.
    # prize 6, distance 6, usage mean 0.75, Psi = (0.25^2 + 0.25^2) / 2 = 0.0625.
    # J = 6 - 0.01 * 6 - 0.1 * 0.0625 = 5.93375.
    ev = evaluate(line3, Plan(((0, 1), (2,))))
    assert ev.prize == pytest.approx(6.0)
    assert ev.distance == pytest.approx(6.0)
    assert ev.balance == pytest.approx(0.0625)
    assert ev.objective == pytest.approx(5.93375)
    assert ev.served == 3 and ev.tcr == pytest.approx(1.0) and ev.unserved == ()
    np.testing.assert_allclose(ev.load, [1.0, 1.0])
    np.testing.assert_allclose(ev.length, [4.0, 2.0])
    np.testing.assert_allclose(ev.usage, [1.0, 0.5])


def test_feasible_plan_has_no_violations(line3):
    """A plan within capacity and range, each target once, breaks nothing."""
    assert violations(line3, Plan(((0, 1), (2,)))) == []


def test_empty_plan_scores_zero_and_rejects_everything(line3):
    """Flying nowhere collects nothing, costs nothing and leaves all targets to the virtual agent."""
    ev = evaluate(line3, Plan.empty(line3))
    assert ev.objective == 0.0 and ev.served == 0 and ev.unserved == (0, 1, 2)
    assert ev.rejected_share == pytest.approx(1.0)


def test_unserved_targets_and_tcr(line3):
    """TCR is the served share; the unserved targets are listed."""
    # UAV 1 alone serves T1: 0 -> (2,0) -> 0 = 4 > 2.5, so use UAV 0: length 4, load 0.5.
    ev = evaluate(line3, Plan(((1,), ())))
    assert ev.served == 1 and ev.tcr == pytest.approx(1 / 3) and ev.unserved == (0, 2)
    # usage [0.5, 0], Psi = 0.0625; J = 3 - 0.04 - 0.00625
    assert ev.objective == pytest.approx(3 - 0.04 - 0.00625)


@pytest.mark.parametrize(
    ("routes", "message"),
    [
        (((2, 0), ()), "UAV 0 carries 1.5 > capacity 1"),  # length 1 + sqrt 2 + 1 = 3.41 <= 4: capacity only
        (((), (1,)), "UAV 1 flies 4 > range 2.5"),  # load 0.5 <= 2: range only
        (((0,), (0,)), "target 0 is served by UAV 0 and again by UAV 1"),
        (((0, 0), ()), "target 0 is served twice by UAV 0"),
        (((5,), ()), "UAV 0 visits unknown target(s) [5] (valid: 0..2)"),
        ((((),)), "plan has 1 routes but the fleet has 2 UAVs"),
    ],
    ids=["capacity", "range", "two-uavs", "twice", "unknown-target", "route-count"],
)
def test_each_constraint_violated_once(line3, routes, message):
    """Each broken constraint is reported once, in words."""
    assert violations(line3, Plan(routes)) == [message]


def test_tolerance_admits_rounding_but_not_more(line3):
    """A route longer than its range by less than TOLERANCE is feasible; by more, it is not."""
    # UAV 1 serves T0: length exactly 2.
    tight = line3.replace(range=np.array([4.0, 2.0 - TOLERANCE / 2]))
    assert violations(tight, Plan(((), (0,)))) == []
    short = line3.replace(range=np.array([4.0, 2.0 - 10 * TOLERANCE]))
    assert len(violations(short, Plan(((), (0,))))) == 1


def test_separate_start_and_end_bases():
    """A route runs from its UAV's start base to its end base; an empty route stays on the ground."""
    inst = Instance(
        depot=[0, 0], xy=[[1, 1]], prize=[1], demand=[0], capacity=[math.inf], range=[3],
        start=[[0, 0]], end=[[2, 0]], alpha=0, beta=0,
    )  # fmt: skip
    assert route_length(inst, 0, (0,)) == pytest.approx(2 * math.sqrt(2))
    assert route_length(inst, 0, ()) == 0.0
    assert evaluate(inst, Plan(((0,),))).objective == pytest.approx(1.0)


def test_unbounded_capacity_has_zero_usage():
    """With capacity inf (Chao instances) the usage rate is 0 and capacity never binds."""
    inst = Instance(depot=[0, 0], xy=[[1, 0]], prize=[1], demand=[5], capacity=[math.inf], range=[2])
    ev = evaluate(inst, Plan(((0,),)))
    assert ev.usage[0] == 0.0 and violations(inst, Plan(((0,),))) == []


def test_instance_is_immutable(line3):
    """Problem data cannot be changed in place; variants come from replace()."""
    with pytest.raises(ValueError):
        line3.prize[0] = 10.0
    with pytest.raises(AttributeError):
        line3.alpha = 1.0  # type: ignore[misc]
    assert line3.replace(alpha=0.5).alpha == 0.5 and line3.alpha == 0.01


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"prize": [1.0, -1.0, 1.0]}, "prize must be finite and >= 0."),
        ({"demand": [0.5, float("nan"), 1.0]}, "demand must be finite and >= 0."),
        ({"capacity": [0.0, 1.0]}, "capacity must be > 0 (inf for unbounded)."),
        ({"range": [1.0, float("inf")]}, "range must be finite and >= 0."),
        ({"range": [1.0]}, "range must have one value per UAV (2)."),
        ({"prize": [1.0]}, "prize must have one value per target (3)."),
        ({"alpha": -0.1}, "alpha must be finite and >= 0."),
        ({"capacity": [], "range": []}, "fleet must have at least one UAV."),
    ],
    ids=["negative-prize", "nan-demand", "zero-capacity", "infinite-range", "short-range", "short-prize",
         "negative-alpha", "empty-fleet"],
)  # fmt: skip
def test_invalid_values_rejected(line3, changes, message):
    """Bad problem data raises ValueError naming the field."""
    with pytest.raises(ValueError) as info:
        line3.replace(**changes)
    assert str(info.value) == message


def test_route_length_from_coordinates_equals_the_matrix_and_builds_none():
    """Checking a plan measures straight legs from the coordinates, bit for bit what Instance.dist
    gives, without building the dense matrix (large missions)."""
    rng = np.random.default_rng(5)
    instance = Instance(
        depot=[0.5, 0.5], xy=rng.uniform(0, 1, (40, 2)), prize=np.ones(40), demand=np.full(40, 0.1),
        capacity=[5.0, 5.0], range=[9.0, 9.0], start=rng.uniform(0, 1, (2, 2)),
    )  # fmt: skip
    plan = Plan((tuple(range(0, 12)), tuple(range(12, 20))))  # lengths about 7 and 5
    lengths = [route_length(instance, k, route) for k, route in enumerate(plan.routes)]
    assert violations(instance, plan) == [] and "dist" not in instance.__dict__
    assert lengths == [
        route_length(instance.replace(dist_matrix=instance.dist), k, r) for k, r in enumerate(plan.routes)
    ]
