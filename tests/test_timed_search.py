"""The local searches on timed missions (issue 28, item 2): polish, its moves, the exchange phase and
the decomposition's plan state check every move in time through models.timing and count the decayed
prize, so they never break a window or the endurance and never lower the exact J; their sub-instances
are Instance.restrict's, timing and metric included (issue 29, item 3); untimed missions are planned
exactly as before."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from models.generate import generate, regime_config
from models.metric import MatrixMetric
from models.neural.training.mission_pool import PoolConfig, allocation_subproblems, perturbed_mission, plan_allocation
from models.planners.exchange import exchange
from models.planners.insertion import CheapestInsertionPlanner
from models.planners.uav_groups import PlanState, group_uavs, sub_problems, sweep_anchors
from models.problem import Instance, Plan, evaluate, violations
from models.repair import repair_routes
from models.search.moves import PolishState, insert, or_opt, remove, swap, two_opt
from models.search.polish import polish_plan
from models.search.timed import insertion_bounds
from models.timing import TIME_TOLERANCE, RouteTimes, Timing, route_times, wind_vector

GOLDEN = Path(__file__).parent / "data" / "untimed_search_before_timing.json"


def timed_mission(seed: int, n: int = 30, k: int = 3) -> Instance:
    """A ``light`` mission (the range binds) with windows on 40 % of the targets, hover times,
    half-lives on 60 %, endurances that bind, different airspeeds and a wind."""
    rng = np.random.default_rng(seed)
    ins = generate(regime_config("light", num_targets=n, num_uavs=k), rng)
    earliest = np.where(rng.random(n) < 0.4, rng.uniform(0, 1.5, n), 0.0)
    timing = Timing.of(
        n,
        k,
        speed=rng.uniform(0.8, 1.2, k),
        endurance=rng.uniform(2.0, 3.0, k),
        service=rng.uniform(0, 0.05, n),
        earliest=earliest,
        latest=earliest + rng.uniform(0.3, 2.0, n),
        half_life=np.where(rng.random(n) < 0.6, rng.uniform(0.5, 3, n), np.inf),
        wind=wind_vector(rng.uniform(0, 0.3), rng.uniform(0, 360)),
    )
    return ins.replace(timing=timing)


def feasible_start(ins: Instance, seed: int) -> Plan:
    """Cheapest insertion planned without time, then repaired in time (windows, endurance)."""
    untimed = CheapestInsertionPlanner().solve(ins.replace(timing=None), 1.0, seed)
    plan = Plan(repair_routes(ins, untimed.routes))
    assert violations(ins, plan) == []
    return plan


@pytest.mark.parametrize("seed", range(4))
def test_every_timed_polish_move_keeps_the_plan_feasible_and_never_lowers_j(seed):
    """Each move made on a timed mission leaves a plan without violations, the exact J (decayed
    prizes) never falls, and the state's J is evaluate's; the moves do improve the plan."""
    ins = timed_mission(seed)
    state = PolishState.of(ins, feasible_start(ins, seed).routes)
    j = evaluate(ins, Plan(tuple(map(tuple, state.routes)))).objective
    start_j, made = j, 0
    for _ in range(200):
        moved = False
        for move in (two_opt, or_opt, insert, swap, remove):
            if move(state):
                plan = Plan(tuple(map(tuple, state.routes)))
                assert violations(ins, plan) == [], move.__name__
                now = evaluate(ins, plan).objective
                assert now >= j - 1e-9, move.__name__
                assert state.objective() == pytest.approx(now, abs=1e-9)
                j, made, moved = now, made + 1, True
        if not moved:
            break
    assert made > 0 and j > start_j + 0.5


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_polish_on_a_timed_mission_improves_j_without_violations(seed):
    """polish_plan's result keeps every window and endurance and has a higher exact J than the start
    (it is not its fall-back: the input plan)."""
    ins = timed_mission(seed)
    start = feasible_start(ins, seed)
    polished = polish_plan(ins, start, time_limit=30.0, seed=seed, max_rounds=5)
    assert violations(ins, polished) == []
    assert evaluate(ins, polished).objective > evaluate(ins, start).objective + 0.5


@pytest.mark.parametrize("seed", range(4))
def test_the_exchange_phase_on_a_timed_mission_keeps_time_and_raises_j(seed):
    """exchange's routes on a timed mission have no violations and a higher exact J than the start."""
    ins = timed_mission(seed)
    start = feasible_start(ins, seed)
    routes = exchange(ins, start.routes, time.perf_counter() + 30.0)
    assert violations(ins, Plan(routes)) == []
    assert evaluate(ins, Plan(routes)).objective > evaluate(ins, start).objective + 0.5


@pytest.mark.parametrize("seed", range(6))
def test_the_insertion_bounds_never_drop_a_place_where_the_target_fits(seed):
    """insertion_bounds are necessary conditions: wherever RouteTimes says a target fits (windows,
    endurance, wind), both bounds hold; and they do drop places (they are not vacuous)."""
    ins = timed_mission(seed)
    plan = feasible_start(ins, seed)
    fits = dropped = 0
    for k, route in enumerate(plan.routes):
        times = RouteTimes(ins, k, route)
        depart, room, fast = insertion_bounds(ins, times)
        nodes = np.r_[ins.start_node(k), route, ins.end_node(k)]
        for u in sorted(set(range(ins.num_targets)) - set(route)):
            d_in = ins.metric.pairs(nodes[:-1], np.full(len(nodes) - 1, u))  # [m + 1]
            d_out = ins.metric.pairs(np.full(len(nodes) - 1, u), nodes[1:])
            may = depart + d_in / fast <= ins.timing.latest[u] + TIME_TOLERANCE
            may &= (d_in + d_out) / fast + ins.timing.service[u] <= room + TIME_TOLERANCE
            for e in range(len(route) + 1):
                if times.insertion_fits(u, e):
                    fits += 1
                    assert may[e], (k, u, e)
                dropped += int(not may[e])
    assert fits > 0 and dropped > 0


def square_mission(latest_2: float) -> Instance:
    """One UAV at speed 1 from the depot (0, 0) over the square t0 (0, 1), t1 (0, 2), t2 (1, 2),
    t3 (1, 1); t2's window closes at ``latest_2``.

    The crossing route t0 t2 t1 t3 is 1 + sqrt 2 + 1 + sqrt 2 + sqrt 2 = 6.243 long and reaches t2
    at 1 + sqrt 2 = 2.414. Its one shortening 2-opt reverses t2 t1: t0 t1 t2 t3, 4 + sqrt 2 = 5.414
    long, reaches t2 at 3 (the other reversals: t2 t0 t1 t3 7.478, t0 t2 t3 t1 6.414, t1 t2 t0 t3
    6.828, t0 t3 t1 t2 6.650, t3 t1 t2 t0 6.243)."""
    xy = np.array([[0.0, 1.0], [0.0, 2.0], [1.0, 2.0], [1.0, 1.0]])
    timing = Timing.of(4, 1, speed=1.0, latest=[np.inf, np.inf, latest_2, np.inf])
    return Instance(
        depot=[0.0, 0.0], xy=xy, prize=np.ones(4), demand=np.zeros(4), capacity=[np.inf], range=[100.0], timing=timing
    )


def test_a_shorter_2opt_that_breaks_a_window_is_refused():
    """With t2's window closing at 2.5, no shortening 2-opt of t0 t2 t1 t3 is made (each reaches t2
    at 3); with the window open, or without time, the best one (t0 t1 t2 t3, 5.414) is."""
    tight = square_mission(2.5)
    assert route_times(tight, 0, [0, 1, 2, 3]).late == (2,)
    assert route_times(tight, 0, [1, 2, 0, 3]).late == (1,)
    state = PolishState.of(tight, [[0, 2, 1, 3]])
    assert not two_opt(state)
    assert state.routes == [[0, 2, 1, 3]] and state.length[0] == pytest.approx(2 + 3 * np.sqrt(2))
    for ins in (square_mission(np.inf), tight.replace(timing=None)):
        state = PolishState.of(ins, [[0, 2, 1, 3]])
        assert two_opt(state)
        assert state.routes == [[0, 1, 2, 3]] and state.length[0] == pytest.approx(4 + np.sqrt(2))


def test_the_plan_state_refuses_a_route_that_breaks_time_and_counts_decayed_prizes():
    """PlanState's J is evaluate's on a timed mission (decayed prizes); offer refuses a route within
    range and capacity that would raise J but closes a window, and takes one that keeps it."""
    timing = Timing.of(4, 1, speed=1.0, latest=[np.inf, np.inf, 2.5, np.inf], half_life=[1.0, 2.0, 3.0, np.inf])
    ins = square_mission(2.5).replace(timing=timing)
    state = PlanState(ins, Plan(((0, 2),)))
    assert state.objective() == pytest.approx(evaluate(ins, Plan(((0, 2),))).objective)
    assert not state.offer([0], [(0, 1, 2, 3)])  # two more targets, but t2 at 3 > 2.5
    assert state.routes == [(0, 2)]
    assert state.offer([0], [(0, 2, 1, 3)])  # t2 at 2.414
    # t0 at 1 (half-life 1), t2 at 1 + sqrt 2 (3), t1 at 2 + sqrt 2 (2), t3 undecayed
    prize = 0.5 + 2 ** (-(1 + np.sqrt(2)) / 3) + 2 ** (-(2 + np.sqrt(2)) / 2) + 1
    assert state.objective() == pytest.approx(prize - 0.01 * (2 + 3 * np.sqrt(2)))
    assert state.objective() == pytest.approx(evaluate(ins, state.plan()).objective)


def matrix_timed(seed: int) -> Instance:
    """A timed 30-target, 3-UAV mission on a matrix metric (every leg 10 % over the straight line),
    with each target's window closing at 10 times its prize (so a sub-instance can be checked
    against its own prizes)."""
    ins = timed_mission(seed)
    timing = Timing.of(
        ins.num_targets,
        ins.num_uavs,
        speed=[0.9, 1.0, 1.1],
        endurance=[2.0, 2.5, 3.0],
        latest=10 * ins.prize,
        half_life=np.where(np.arange(ins.num_targets) % 2, 2.0, np.inf),
    )
    return ins.replace(metric=MatrixMetric(1.1 * ins.dist), timing=timing)


def test_decomposition_sub_problems_carry_the_timing_and_the_metric():
    """Each sub-problem's instance is the mission restricted to its targets and UAVs: the matrix
    metric over its nodes, each target's window and half-life, each UAV's speed and endurance; its
    warm start is flown at the mission's times."""
    ins = matrix_timed(0)
    n, k = ins.num_targets, ins.num_uavs
    start = feasible_start(ins, 0)
    state = PlanState(ins, start)
    anchors = sweep_anchors(ins)
    problems = sub_problems(state, anchors, group_uavs(anchors, 2, np.random.default_rng(0)), 12, 3)
    assert len(problems) == 2
    for p in problems:
        sub, t, u = p.instance, p.targets, p.uavs
        nodes = np.r_[t, n + u, n + k + u]
        assert isinstance(sub.metric, MatrixMetric)
        np.testing.assert_array_equal(sub.dist, ins.dist[np.ix_(nodes, nodes)])
        assert sub.timing is not None and ins.timing is not None
        np.testing.assert_array_equal(sub.timing.latest, ins.timing.latest[t])
        np.testing.assert_array_equal(sub.timing.half_life, ins.timing.half_life[t])
        np.testing.assert_array_equal(sub.timing.speed, ins.timing.speed[u])
        np.testing.assert_array_equal(sub.timing.endurance, ins.timing.endurance[u])
        for j, uav in enumerate(u.tolist()):
            mine, theirs = route_times(sub, j, p.initial.routes[j]), route_times(ins, uav, start.routes[uav])
            np.testing.assert_allclose(mine.start, theirs.start)
            np.testing.assert_allclose(mine.fraction, theirs.fraction)


def test_router_pool_sub_problems_and_perturbed_missions_carry_the_timing_and_the_metric():
    """A one-UAV pool sub-problem keeps the mission's matrix metric and timing (each window closes at
    10 times its target's prize there too) and replays its route at the mission's times; a
    perturbed mission keeps both for its kept targets."""
    ins = matrix_timed(1)
    n, k = ins.num_targets, ins.num_uavs
    start = feasible_start(ins, 1)
    config = PoolConfig(copies=0, kmeans_draws=0)
    subs = allocation_subproblems(ins, plan_allocation(ins, start.routes), config, np.random.default_rng(0))
    flying = [uav for uav, route in enumerate(start.routes) if route]
    assert len(subs) == len(flying) > 0
    for sub, uav in zip(subs, flying, strict=True):
        one, route = sub.instance, start.routes[uav]
        assert one.timing is not None and isinstance(one.metric, MatrixMetric)
        np.testing.assert_array_equal(one.timing.latest, 10 * one.prize)
        np.testing.assert_array_equal(one.timing.speed, ins.timing.speed[[uav]])
        np.testing.assert_array_equal(one.depot, ins.start[uav])
        replay = route_times(one, 0, list(range(len(route))))
        np.testing.assert_allclose(replay.start, route_times(ins, uav, route).start)
        assert violations(one, Plan((tuple(range(len(route))),))) == []
    copy = perturbed_mission(ins, PoolConfig(), np.random.default_rng(2))
    kept = np.array([int(np.flatnonzero(ins.prize == p)[0]) for p in copy.prize])  # prizes are distinct
    assert copy.timing is not None and 0 < len(kept) < n
    np.testing.assert_array_equal(copy.timing.latest, 10 * copy.prize)
    np.testing.assert_array_equal(copy.timing.half_life, ins.timing.half_life[kept])
    nodes = np.r_[kept, n + np.arange(2 * k)]
    np.testing.assert_array_equal(copy.dist, ins.dist[np.ix_(nodes, nodes)])


@pytest.mark.parametrize("name", sorted(json.loads(GOLDEN.read_text())))
def test_untimed_missions_are_searched_exactly_as_before_the_timing(name):
    """On untimed missions polish, the exchange phase, the plan state and the sub-problems give the
    plans and numbers that the code before the timing gave (tests/data/untimed_search_before_timing.json,
    written by it from the same starts)."""
    golden = json.loads(GOLDEN.read_text())[name]
    regime, n, k, seed = name.split("-")
    ins = generate(
        regime_config(regime, num_targets=int(n[1:]), num_uavs=int(k[1:])), np.random.default_rng(int(seed[4:]))
    )
    start = Plan(tuple(map(tuple, golden["start"])))
    polished = polish_plan(ins, start, time_limit=60.0, seed=int(seed[4:]), max_rounds=5)
    assert [list(r) for r in polished.routes] == golden["polish"]
    assert evaluate(ins, polished).objective == pytest.approx(golden["polish_j"], rel=0, abs=1e-12)
    assert [list(r) for r in exchange(ins, start.routes, time.perf_counter() + 60.0)] == golden["exchange"]
    state = PlanState(ins, start)
    state.offer([0], [tuple(golden["offered"][0])])
    assert state.objective() == pytest.approx(golden["state_j"], rel=0, abs=1e-12)
    anchors = sweep_anchors(ins)
    groups = group_uavs(anchors, 2, np.random.default_rng(int(seed[4:])))
    got = [[p.targets.tolist(), p.uavs.tolist()] for p in sub_problems(state, anchors, groups, 20, 5)]
    assert got == golden["sub_problems"]
