"""PyVRP, decompose and auto on timed missions (issue 28, item 3): windows, waiting, endurance, the
landing time, wind and airspeeds in PyVRP's own terms, decaying value as tiers; untimed missions are
planned exactly as before."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from models.generate import regime_set
from models.planners import get_planner
from models.planners.auto import AutoPlanner
from models.planners.decompose import DecomposePlanner
from models.planners.pyvrp_planner import PyVRPPlanner, _models
from models.planners.pyvrp_timing import Clock, value_tiers
from models.problem import Instance, Plan, evaluate, route_length, violations
from models.search.relocate import improve, route_value
from models.timing import Timing, avalanche_curve, route_times, value_fraction, wind_vector

GOLDEN = Path(__file__).parent / "data" / "untimed_pyvrp_before_timing.json"
#: PyVRP's work limit in these tests, with a clock that does not bind.
ITERATIONS, LIMIT_S = 300, 30.0


def line(timing: Timing, n: int = 3, **fields) -> Instance:
    """Targets at x = 1, 2, ..., n on a line from the depot at 0, prize 1 each, range 100, one UAV."""
    xy = [[i + 1.0, 0.0] for i in range(n)]
    k = len(timing.speed)
    return Instance(
        depot=[0, 0],
        xy=xy,
        prize=np.ones(n),
        demand=np.zeros(n),
        capacity=[math.inf] * k,
        range=[100.0] * k,
        beta=0.0,
        timing=timing,
        **fields,
    )


def solve(instance: Instance, seed: int = 0) -> Plan:
    plan = PyVRPPlanner(max_iterations=ITERATIONS).solve(instance, LIMIT_S, seed)
    assert violations(instance, plan) == []
    return plan


def test_a_late_window_is_waited_for():
    """Target 0 (x = 1) closes at 1.5, so it comes first; target 2 (x = 3) opens at 8: the UAV arrives at
    3 and waits 5 minutes airborne, then lands at 11. All three are served in the order 0, 1, 2."""
    instance = line(Timing.of(3, 1, speed=1.0, earliest=[0, 0, 8], latest=[1.5, np.inf, 9]))
    plan = solve(instance)
    assert plan.routes == ((0, 1, 2),)
    times = route_times(instance, 0, plan.routes[0])
    np.testing.assert_allclose(times.start, [1.0, 2.0, 8.0])
    np.testing.assert_allclose(times.wait, [0.0, 0.0, 5.0])
    assert times.landing == pytest.approx(11.0)


def test_waiting_counts_against_the_endurance():
    """Target 2 (x = 3) opens at 8 and the endurance is 7 minutes: flown 0, 1, 2 the UAV is airborne 11
    (a 5-minute wait); flown 2, 1, 0 it takes off at 5, starts 2 at 8 and lands at 11, airborne 6."""
    instance = line(Timing.of(3, 1, speed=1.0, endurance=7.0, earliest=[0, 0, 8], latest=[np.inf, np.inf, 9]))
    plan = solve(instance)
    assert plan.routes == ((2, 1, 0),)
    times = route_times(instance, 0, plan.routes[0])
    assert times.takeoff == pytest.approx(5.0) and times.airborne == pytest.approx(6.0)


def test_the_landing_time_limits_the_route():
    """Target 2 (x = 3) and back takes 6 minutes: a landing by 5.9 leaves it out, by 6 lets it in."""
    late = solve(line(Timing.of(3, 1, land_by=6.0)).restrict([2]))
    early = solve(line(Timing.of(3, 1, land_by=5.9)).restrict([2]))
    assert late.routes == ((0,),) and early.routes == ((),)


def test_a_window_at_the_exact_arrival_is_kept():
    """Targets at x = 1.1 and 2.3 closing at 1.1 and 2.3, when a UAV of speed 1 arrives (no rounding in
    PyVRP's favour or against it: both are served)."""
    timing = Timing.of(2, 1, speed=1.0, latest=[1.1, 2.3])
    instance = line(timing, n=2).replace(xy=[[1.1, 0.0], [2.3, 0.0]])
    assert solve(instance).routes == ((0, 1),)


def test_a_tailwind_makes_a_window_a_headwind_misses():
    """Target at x = 3 closing at 2.5, airspeed 1: in a wind of 0.5 blowing east the UAV makes 1.5 out
    (start 2) and 0.5 back (6 minutes); in calm it would start at 3, and against the wind at 6."""
    east = wind_vector(0.5, 270.0)  # from the west: blows east
    timing = Timing.of(1, 1, speed=1.0, latest=2.5, wind=east)
    instance = line(timing, n=1).replace(xy=[[3.0, 0.0]])
    plan = solve(instance)
    assert plan.routes == ((0,),)
    times = route_times(instance, 0, plan.routes[0])
    assert times.start[0] == pytest.approx(2.0) and times.landing == pytest.approx(8.0)
    calm = instance.replace(timing=Timing.of(1, 1, speed=1.0, latest=2.5))
    west = instance.replace(timing=Timing.of(1, 1, speed=1.0, latest=2.5, wind=-east))
    assert solve(calm).routes == ((),) and solve(west).routes == ((),)


def test_only_the_fast_uav_makes_the_window():
    """Target at x = 4 closing at 2.5: the UAV of airspeed 2 starts it at 2, the one of airspeed 1 could
    not before 4 (one duration matrix per airspeed)."""
    timing = Timing.of(1, 2, speed=[1.0, 2.0], latest=2.5)
    instance = line(timing, n=1).replace(xy=[[4.0, 0.0]])
    assert solve(instance).routes == ((), (0,))


def decaying_corner() -> Instance:
    """Start (0, 0), end (-0.2, 0); A (-1, 0) is worth 1 until minute 2 and 0.1 from minute 3; B (3, 0)
    and C (3, 1) keep their prize 1; airspeed 1, alpha 0.01.

    The shortest tour start, B, C, A, end is 3 + 1 + sqrt(17) + 0.8 = 8.92 and reaches A at 8.12 (value
    0.1); start, A, C, B, end is 1 + sqrt(17) + 1 + 3.2 = 9.32 and reaches A at 1 (value 1): 0.9 more
    prize for 0.4 more length (0.004 of J)."""
    curve = ((0.0, 1.0), (2.0, 1.0), (3.0, 0.1))
    return Instance(
        depot=[0, 0],
        xy=[[-1, 0], [3, 0], [3, 1]],
        prize=[1, 1, 1],
        demand=[0, 0, 0],
        capacity=[math.inf],
        range=[100.0],
        end=[[-0.2, 0.0]],
        beta=0.0,
        timing=Timing.of(3, 1, speed=1.0, curves={0: curve}),
    )


def without_curves(instance: Instance) -> Instance:
    """The same mission with every value kept whole (no half-life, no curve)."""
    t = instance.timing
    assert t is not None
    flat = Timing.of(instance.num_targets, instance.num_uavs, speed=t.speed, endurance=t.endurance, ready=t.ready)
    flat = Timing(t.speed, t.endurance, t.ready, t.land_by, t.service, t.earliest, t.latest, flat.half_life, {}, t.wind)
    return instance.replace(timing=flat)


def test_planning_with_the_curves_serves_the_decaying_target_first():
    """On decaying_corner the plan made with the value curves flies A first (J = 3 - 0.0932), the plan
    made without them the shortest tour (A last): scored with the curves it collects 0.9 less."""
    instance = decaying_corner()
    aware = solve(instance)
    unaware = solve(without_curves(instance))
    assert aware.routes == ((0, 2, 1),) and unaware.routes == ((1, 2, 0),)
    assert evaluate(instance, aware).objective == pytest.approx(3 - 0.01 * (1 + math.sqrt(17) + 1 + 3.2))
    assert evaluate(instance, aware).prize - evaluate(instance, unaware).prize == pytest.approx(0.9)


def test_value_tiers_bound_the_value_from_below():
    """A target on the avalanche curve gets tiers of non-increasing value, each the curve's value at its
    deadline, the last one open (its latest start: none); a target with no decay gets one tier (latest, 1)."""
    timing = Timing.of(2, 1, speed=0.05, endurance=60.0, curves={0: avalanche_curve()})
    instance = line(timing, n=2).replace(xy=[[0.3, 0.0], [0.6, 0.0]])
    tiers = value_tiers(instance)
    deadlines, fractions = tiers[0]
    assert 2 <= len(deadlines) <= 8 and deadlines[-1] == np.inf
    assert (np.diff(deadlines[:-1]) > 0).all() and (np.diff(fractions) <= 0).all()
    first = np.zeros(len(deadlines) - 1, dtype=int)
    np.testing.assert_allclose(fractions[:-1], value_fraction(timing, first, deadlines[:-1]))
    # the last tier's value is the curve's at the horizon (the endurance: minute 60)
    assert fractions[-1] == pytest.approx(float(value_fraction(timing, np.array([0]), np.array([60.0]))[0]))
    assert [d.tolist() for d in tiers[1]] == [[np.inf], [1.0]]


def test_large_decaying_missions_get_one_model_of_whole_prizes():
    """Below ``tier_targets`` a decaying mission gets whole prizes then tiers, from it on one model of
    whole prizes with the larger share of the time for the exact decayed J ("decay"); a mission
    without decay one model of whole prizes whatever its size. The "decay" plan (N = 40, K = 3) keeps
    the rule."""
    instance = regime_set("sar", 40, 3, 1, seed=2)[0]
    assert _models(instance, 41) == ["whole", "tiers"] and _models(instance, 40) == ["decay"]
    assert _models(without_curves(instance), 1) == ["whole"]
    plan = PyVRPPlanner(max_iterations=ITERATIONS, tier_targets=40).solve(instance, LIMIT_S, 0)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).served >= 30


def test_the_clock_rounds_durations_up_and_deadlines_down():
    """At 2 units a minute, 1.2 minutes are 3 units as a duration and 2 as a deadline; 1.5 stays 3 both
    ways despite float noise (0.1 * 3 * 5 = 1.5000000000000002)."""
    clock = Clock(2.0)
    assert clock.up(1.2) == 3 and clock.down(1.2) == 2
    assert clock.up(0.1 * 3 * 5) == 3 and clock.down(0.1 * 3 * 5) == 3
    assert clock.limit(np.inf) is None


def timed_mission(n: int, k: int, seed: int) -> Instance:
    """A generated ``sar`` mission (airspeeds, hover times, half of the targets on the avalanche curve) with
    windows of 15 minutes opening in the first 30 and an endurance of 40 minutes: waits and endurance bind."""
    instance = regime_set("sar", n, k, 1, seed=seed)[0]
    t = instance.timing
    assert t is not None
    rng = np.random.default_rng(seed)
    earliest = rng.uniform(0, 30, n)
    timing = Timing(
        t.speed, np.full(k, 40.0), t.ready, t.land_by, t.service, earliest, earliest + 15, t.half_life, t.curves, t.wind
    )
    return instance.replace(timing=timing)


@pytest.mark.slow
@pytest.mark.parametrize(
    "planner",
    [
        PyVRPPlanner(max_iterations=200),
        AutoPlanner(iterations=100),
        DecomposePlanner(group_size=2, rounds=2, iterations=50),
    ],
    ids=["pyvrp", "auto", "decompose"],
)
def test_generated_timed_missions_are_planned_feasibly(planner):
    """On a timed mission with windows, waits, endurance and decay every planner's plan keeps them all
    (models.problem.violations, re-timed by the rule) and serves targets."""
    instance = timed_mission(40, 4, seed=5)
    plan = planner.solve(instance, LIMIT_S, 0)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).served >= 10


@pytest.mark.slow
def test_pyvrp_plans_with_the_decay_above_pyvrp_without_it():
    """On a generated sar mission (N = 40, K = 3), the plan made with the value curves collects more
    decayed J than the plan made without them, both scored with the curves."""
    instance = regime_set("sar", 40, 3, 1, seed=2)[0]
    aware = evaluate(instance, solve(instance)).objective
    unaware = evaluate(instance, solve(without_curves(instance))).objective
    assert aware > unaware


def test_improve_only_raises_the_exact_objective():
    """The exact post-optimisation from the empty plan inserts targets and never breaks the rule."""
    instance = timed_mission(30, 3, seed=8)
    empty = tuple(() for _ in range(instance.num_uavs))
    routes = improve(instance, empty, until=math.inf)
    plan = Plan(routes)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).objective > 0


def test_a_swap_brings_in_a_better_target_where_the_payload_is_full():
    """One UAV of payload 1 serves target 0 (prize 1); target 1 (prize 5, as near) does not fit beside
    it: improve swaps them, as no insertion can."""
    from models.search.relocate import _Plan, _swap

    instance = line(Timing.of(2, 1, speed=1.0), n=2).replace(
        prize=np.array([1.0, 5.0]), demand=np.array([1.0, 1.0]), capacity=np.array([1.0])
    )
    plan = _Plan(instance, [[0]])
    assert plan.best_insertion(1)[0] == -np.inf  # no room
    assert _swap(plan, 1) and plan.routes == [[1]] and plan.served.tolist() == [False, True]
    assert improve(instance, [[0]], until=math.inf) == ((1,),)


def test_a_reversal_serves_the_decaying_target_first():
    """Target 0 at (1, 0) keeps its value, target 1 at (0, 1) halves it every 0.5 min (airspeed 1 per
    minute): flown 0 then 1, target 1 is reached at 1 + sqrt(2) min (3.5 % of its prize); reversed,
    at 1 min (25 %), with the same length. The reversal move takes it; on the better order it finds none."""
    from models.search.relocate import _Plan, _reverse

    instance = Instance(
        depot=[0, 0],
        xy=[[1.0, 0.0], [0.0, 1.0]],
        prize=np.ones(2),
        demand=np.zeros(2),
        capacity=[math.inf],
        range=[100.0],
        beta=0.0,
        timing=Timing.of(2, 1, speed=1.0, half_life=[np.inf, 0.5]),
    )
    plan = _Plan(instance, [[0, 1]])
    before = evaluate(instance, Plan(((0, 1),))).objective
    assert _reverse(plan, 0, until=math.inf) and plan.routes == [[1, 0]]
    after = evaluate(instance, Plan(((1, 0),))).objective
    assert after - before == pytest.approx(0.25 - 2 ** (-(1 + math.sqrt(2)) / 0.5))
    assert not _reverse(plan, 0, until=math.inf)


def test_the_registry_says_pyvrp_decompose_and_auto_honour_time():
    from models.planners import planner_spec

    assert all(planner_spec(name).honours_time for name in ("pyvrp", "decompose", "auto"))


@pytest.mark.parametrize("key", sorted(json.loads(GOLDEN.read_text())))
def test_untimed_plans_are_unchanged(key):
    """Without a timing, pyvrp, auto and decompose return for a seed exactly the routes they returned
    before time existed (tests/data/untimed_pyvrp_before_timing.json, made by the code of 171f19b)."""
    name, regime, size = key.split("/")
    n, k = map(int, size.split("x"))
    instance = regime_set(regime, n, k, 1, seed=3)[0]
    planner = {
        "pyvrp": PyVRPPlanner(max_iterations=200),
        "auto": AutoPlanner(iterations=100),
        "decompose": DecomposePlanner(group_size=2, rounds=2, iterations=50, exchange_share=0.0),
    }[name]
    expected = tuple(tuple(r) for r in json.loads(GOLDEN.read_text())[key])
    assert planner.solve(instance, 60.0, 1).routes == expected


@pytest.mark.slow
def test_get_planner_plans_a_timed_mission():
    """The registry's pyvrp on decaying_corner: the same plan as the class."""
    assert get_planner("pyvrp").solve(decaying_corner(), 2.0, 0).routes == ((0, 2, 1),)


@pytest.mark.parametrize("share", [-0.1, 1.0, math.nan])
@pytest.mark.parametrize("field", ["polish_share", "decay_polish_share"])
def test_a_polish_share_outside_0_1_is_rejected(field, share):
    with pytest.raises(ValueError, match=field):
        PyVRPPlanner(**{field: share})


def test_tier_targets_below_1_is_rejected():
    with pytest.raises(ValueError, match="tier_targets"):
        PyVRPPlanner(tier_targets=0)


def test_duration_matrices_are_the_rules_minutes_rounded_up_one_per_airspeed():
    """Each UAV's PyVRP durations are ceil(scale * travel_minutes) for every leg (a wind from 250
    degrees makes them asymmetric); UAVs of one airspeed share one matrix."""
    from models.planners.pyvrp_timing import duration_matrices
    from models.timing import travel_minutes

    instance = timed_mission(25, 4, seed=3)
    t = instance.timing
    assert t is not None
    speed = np.array([0.5, 0.8, 0.5, 0.8]) * float(t.speed.mean())
    wind = wind_vector(0.2 * float(speed.min()), 250.0)
    instance = instance.replace(timing=dataclasses.replace(t, speed=speed, wind=wind))
    clock = Clock.of(instance, 1e3)
    nodes = np.r_[instance.start_node(0), np.arange(25)]
    matrices, profile = duration_matrices(instance, nodes, clock)
    assert len(matrices) == 2 and profile[0] == profile[2] != profile[1] == profile[3]
    a, b = np.meshgrid(nodes, nodes, indexing="ij")
    for k in range(4):
        expected = clock.up(travel_minutes(instance, k, a.reshape(-1), b.reshape(-1))).reshape(a.shape)
        np.fill_diagonal(expected, 0)
        np.testing.assert_array_equal(matrices[profile[k]], expected)
    assert not np.array_equal(matrices[0], matrices[0].T)  # the wind


def test_resequence_reorders_a_late_route_and_stops_at_its_deadline():
    """Target 0 (x = 1) closes at 1.5: flown second (after x = 2) it is late, first it fits; with its
    deadline already passed resequence returns the route as it is. Its lateness of any order is the
    rule's (relocate.lateness)."""
    from models.search.relocate import _Orders, lateness, resequence

    instance = line(Timing.of(2, 1, speed=1.0, latest=[1.5, np.inf]), n=2)
    assert lateness(instance, 0, (1, 0)) == pytest.approx(1.5)
    assert resequence(instance, 0, (1, 0)) == (0, 1)
    assert resequence(instance, 0, (1, 0), until=0.0) == (1, 0)
    mission = timed_mission(40, 3, seed=4)
    route = list(range(0, 40, 3))
    orders = _Orders(mission, 1, route)
    rng = np.random.default_rng(0)
    for _ in range(5):
        order = rng.permutation(len(route)).tolist()
        flown = [route[p] for p in order]
        assert orders.lateness(order) == pytest.approx(lateness(mission, 1, flown), abs=1e-9)
        assert orders.lengths(order) == pytest.approx(route_length(mission, 1, flown))
        value = orders.value(order)
        assert (value is None) == (not route_times(mission, 1, flown).feasible)
        if value is not None:
            assert value == pytest.approx(route_value(mission, 1, flown))


@pytest.mark.slow
def test_a_timed_pyvrp_run_keeps_its_time_limit():
    """On a timed mission of 300 targets and 8 UAVs at 3 s, the model building, both searches and the
    post-passes together end within the limit (plus a margin for a loaded machine)."""
    instance = timed_mission(300, 8, seed=6)
    plan = PyVRPPlanner().solve(instance, 3.0, 0)
    assert plan.wall_s <= 3.0 + 0.5
    assert violations(instance, plan) == []
