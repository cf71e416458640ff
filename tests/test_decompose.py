"""Spec tests of the decomposition planner (``decompose``) and of ``auto``."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from models.generate import GeneratorConfig, generate, regime_set
from models.planners import get_planner
from models.planners.auto import AutoPlanner
from models.planners.decompose import DecomposePlanner, _fair_stops
from models.planners.pyvrp_planner import PyVRPPlanner
from models.planners.uav_groups import PlanState, group_uavs, sub_problems, sweep_anchors
from models.problem import Instance, Plan, evaluate, violations

#: A small work limit: the clock never binds, so plans are repeatable (the rounds alone: no exchange phase).
QUICK = DecomposePlanner(group_size=3, max_targets=60, iterations=40, exchange_share=0.0)


def mission(n: int, k: int, index: int) -> Instance:
    """A generated mission (paper Section 5.1) with its depot at a random point, as in the large benchmark."""
    rng = np.random.default_rng([77, n, k, index])
    instance = generate(GeneratorConfig(num_targets=n, num_uavs=k), rng, name=f"n{n}-k{k}-{index}")
    return instance.replace(depot=rng.uniform(0, 1, size=2), start=None, end=None)


def line3_plans() -> list[Plan]:
    """Plans of the conftest ``line3`` mission, feasible or not, to score both ways."""
    return [Plan(((0,), (1,))), Plan(((0, 1), ())), Plan(((), (2,))), Plan(((), ()))]


def test_plan_state_objective_equals_evaluate(line3):
    """PlanState scores a plan exactly as models.problem.evaluate does (Eq. (1)), without the matrix."""
    for plan in line3_plans():
        assert PlanState(line3, plan).objective() == evaluate(line3, plan).objective
    big = mission(300, 8, 0)
    plan = PyVRPPlanner(max_iterations=50).solve(big, 10, 0)
    assert PlanState(big, plan).objective() == pytest.approx(evaluate(big, plan).objective, abs=1e-9)


def test_offer_accepts_only_feasible_routes_that_do_not_lower_j(line3):
    """UAV 1 (range 2.5) cannot fly T1 and back via T0 (4 > 2.5); a target twice is refused; a gain is kept."""
    state = PlanState(line3, Plan(((0,), ())))
    assert not state.offer([1], [(0, 1)])  # range 2.5 < 1 + 1 + 2
    assert not state.offer([1], [(0,)])  # T0 is UAV 0's
    # UAV 1 -> T1 alone: length 4 > 2.5, refused; UAV 0 -> T0, T1: length 4 <= 4, load 1 <= 1, J rises.
    assert not state.offer([1], [(1,)])
    before = state.objective()
    assert state.offer([0], [(0, 1)])
    assert state.objective() > before
    assert state.plan().routes == ((0, 1), ())
    assert not state.offer([0], [(0,)])  # 5 - 0.04 - ... -> 2 - 0.02 - ...: J would drop


def test_groups_and_sub_problems_share_no_uav_and_no_target():
    """One round's sub-problems are disjoint, cover every UAV and hold at most max_targets targets."""
    instance = mission(400, 10, 1)
    state = PlanState(instance, PyVRPPlanner(max_iterations=30).solve(instance, 10, 0))
    anchors = state.anchors(sweep_anchors(instance))
    groups = group_uavs(anchors, 3, np.random.default_rng(0))
    assert sorted(np.concatenate(groups).tolist()) == list(range(10))
    problems = sub_problems(state, anchors, groups, max_targets=80)
    targets = np.concatenate([p.targets for p in problems])
    assert len(targets) == len(set(targets.tolist()))
    for problem in problems:
        routed = sum(len(state.routes[k]) for k in problem.uavs)
        assert len(problem.targets) <= max(80, routed)
        # The warm start is the group's current routes, in sub-instance indices.
        back = [tuple(problem.targets[list(r)]) for r in problem.initial.routes]
        assert back == [state.routes[k] for k in problem.uavs]


def test_a_group_whose_routes_fill_max_targets_still_sees_min_pool_unserved_targets():
    """With max_targets below a group's routed targets, the sub-problem holds all routed targets plus
    min(min_pool, unserved in its cells) unserved ones; with min_pool = 0 it holds no unserved one."""
    instance = mission(400, 10, 1)
    state = PlanState(instance, PyVRPPlanner(max_iterations=30).solve(instance, 10, 0))
    anchors = state.anchors(sweep_anchors(instance))
    groups = group_uavs(anchors, 3, np.random.default_rng(0))
    unserved = np.flatnonzero(~state.served)
    cell = cKDTree(anchors).query(instance.xy[unserved])[1]
    for min_pool in (0, 7):
        for group, problem in zip(groups, sub_problems(state, anchors, groups, 5, min_pool), strict=True):
            routed = sum(len(state.routes[k]) for k in group)
            assert routed > 5
            assert len(problem.targets) == routed + min(min_pool, int(np.isin(cell, group).sum()))


def test_fair_stops_share_the_time_by_waves():
    """4 solves, 1 worker, 8 s: stops at 2, 4, 6, 8 s; 2 workers: waves of two at 4 and 8 s; 5 solves on
    2 workers: 3 waves."""
    assert _fair_stops(0.0, 8.0, 4, 1) == [2.0, 4.0, 6.0, 8.0]
    assert _fair_stops(10.0, 18.0, 4, 2) == [14.0, 14.0, 18.0, 18.0]
    assert _fair_stops(0.0, 6.0, 5, 2) == [2.0, 2.0, 4.0, 4.0, 6.0]


@pytest.mark.slow
def test_decompose_serves_a_range_bound_mission_as_pyvrp_does():
    """Light demands (the range binds), 300 targets, 10 UAVs: PyVRP on the whole mission serves all 300;
    decompose with groups whose routes fill max_targets serves all 300 too, feasibly."""
    instance = regime_set("light", 300, 10, 1, seed=3)[0]
    whole = PyVRPPlanner(max_iterations=300).solve(instance, 30, 0)
    assert evaluate(instance, whole).served == 300
    planner = DecomposePlanner(group_size=3, max_targets=60, range_pool=30, rounds=4, range_iterations=100)
    plan = planner.solve(instance, 30, 0)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).served == 300


@pytest.mark.slow
@pytest.mark.parametrize("index", range(10))
def test_improvement_never_returns_a_worse_or_infeasible_plan_than_its_construction(index):
    """Rounds after the construction (rounds=1) never lower J and never break a constraint."""
    instance = mission(40 + 15 * index, 3 + index, index)
    built = replace(QUICK, rounds=1).solve(instance, 30, index)
    improved = replace(QUICK, rounds=4).solve(instance, 30, index)
    assert violations(instance, built) == [] and violations(instance, improved) == []
    assert evaluate(instance, improved).objective >= evaluate(instance, built).objective


@pytest.mark.slow
@pytest.mark.parametrize("index", range(4))
def test_the_exchange_phase_never_lowers_j_and_keeps_the_plan_feasible(index):
    """The same rounds with the final exchange (exchange_share > 0) give a feasible plan with J at least as high."""
    instance = mission(200 + 100 * index, 4 + 2 * index, index)
    rounds = replace(QUICK, rounds=2).solve(instance, 30, index)
    exchanged = replace(QUICK, rounds=2, exchange_share=0.1).solve(instance, 30, index)
    assert violations(instance, exchanged) == []
    assert evaluate(instance, exchanged).objective >= evaluate(instance, rounds).objective


@pytest.mark.slow
def test_improvement_rounds_raise_j_on_a_larger_mission():
    """On 300 targets and 12 UAVs the improvement rounds find a strictly better plan than the construction."""
    instance = mission(300, 12, 0)
    built = DecomposePlanner(iterations=30, group_size=3, rounds=1).solve(instance, 30, 0)
    improved = DecomposePlanner(iterations=30, group_size=3, rounds=5).solve(instance, 30, 0)
    assert evaluate(instance, improved).objective > evaluate(instance, built).objective + 0.5


@pytest.mark.slow
def test_parallel_and_serial_runs_give_the_same_plan_under_a_work_limit():
    """workers=2 and workers=1 return the same routes for a seed when rounds binds; another seed differs."""
    instance = mission(240, 9, 2)
    serial = DecomposePlanner(group_size=3, iterations=40, rounds=3, workers=1)
    parallel = DecomposePlanner(group_size=3, iterations=40, rounds=3, workers=2)
    plan = serial.solve(instance, 60, 5)
    assert parallel.solve(instance, 60, 5).routes == plan.routes
    assert serial.solve(instance, 60, 5).routes == plan.routes
    assert serial.solve(instance, 60, 6).routes != plan.routes


@pytest.mark.slow
def test_time_limit_is_kept_and_the_dense_matrix_never_built():
    """Until the clock: on time (within 0.3 s), feasible, and Instance.dist is never computed."""
    instance = mission(1500, 15, 3)
    start = time.perf_counter()
    plan = get_planner("decompose:workers=2").solve(instance, 3.0, 0)
    assert time.perf_counter() - start < 3.3
    assert "dist" not in instance.__dict__  # cached_property: set only once read
    assert sum(map(len, plan.routes)) > 100
    assert PlanState(instance, plan).objective() > 0


def test_empty_mission_gives_the_empty_plan():
    """No targets: every UAV stays on the ground."""
    instance = mission(0, 3, 0)
    assert DecomposePlanner().solve(instance, 1, 0).routes == ((), (), ())


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"group_size": 0}, "group_size must be >= 1"),
        ({"max_targets": 0}, "max_targets must be >= 1"),
        ({"iterations": 0}, "iterations must be >= 1"),
        ({"workers": 0}, "workers must be >= 1"),
        ({"rounds": -1}, "rounds must be >= 0"),
        ({"range_iterations": 0}, "range_iterations must be >= 1"),
        ({"range_pool": -1}, "min_pool and range_pool must be >= 0"),
        ({"full_use": 0.0}, r"full_use must be in \(0, 1\]"),
    ],
)
def test_bad_options_are_named(options, message):
    """Each bad option raises ValueError naming the field."""
    with pytest.raises(ValueError, match=message):
        DecomposePlanner(**options)


@pytest.mark.parametrize(
    ("regime", "full_use", "pools"),
    [
        ("light", 0.9, [20, 20]),  # the demands fit the fleet's capacity: the range binds from the start
        ("paper", 0.01, [10, 10]),  # the payload binds and the construction uses it
        ("paper", 1.0, [10, 20]),  # ... unless its routes leave payload unused: then from round 1 on
    ],
)
def test_range_bound_missions_keep_the_larger_pool_and_solves(monkeypatch, regime, full_use, pools):
    """Each round's sub-problems get ``min_pool`` and ``iterations`` where the payload binds, else
    ``range_pool`` and ``range_iterations``."""
    import models.planners.decompose as decompose

    seen: list[int] = []

    def spy(state, anchors, groups, max_targets, min_pool):
        seen.append(min_pool)
        return sub_problems(state, anchors, groups, max_targets, min_pool)

    monkeypatch.setattr(decompose, "sub_problems", spy)
    instance = regime_set(regime, 120, 4, 1, seed=5)[0]
    planner = replace(QUICK, min_pool=10, range_pool=20, rounds=2, full_use=full_use)
    plan = planner.solve(instance, 30, 0)
    assert seen == pools
    assert violations(instance, plan) == []


def test_registry_options_set_the_fields():
    """decompose:key=value and auto:key=value set the dataclass fields."""
    planner = get_planner("decompose:workers=2:rounds=3")
    assert (planner.workers, planner.rounds, planner.name) == (2, 3, "decompose:workers=2:rounds=3")
    assert get_planner("auto:large_targets=50").large_targets == 50


def test_auto_switches_to_decompose_at_its_threshold():
    """auto takes pyvrp below large_targets targets (default 500) and decompose from there on, unless
    the payload cannot bind and the mission has at most whole_targets targets."""
    auto = get_planner("auto")
    assert auto.large_targets == 500
    assert isinstance(auto.choose(mission(300, 6, 0)), PyVRPPlanner)
    assert isinstance(auto.choose(mission(499, 10, 0)), PyVRPPlanner)
    assert isinstance(auto.choose(mission(500, 10, 0)), DecomposePlanner)
    assert isinstance(auto.choose(mission(10000, 100, 0)), DecomposePlanner)
    # Light demands (the payload cannot bind): PyVRP on the whole mission up to whole_targets (3000).
    light = mission(3000, 40, 0)
    light = light.replace(demand=light.demand / 10)
    assert isinstance(auto.choose(light), PyVRPPlanner)
    assert isinstance(replace(auto, whole_targets=2999).choose(light), DecomposePlanner)
    assert AutoPlanner(workers=2).choose(mission(1000, 20, 0)).workers == 2


def test_auto_plan_is_the_better_of_insertion_and_cold_pyvrp_when_the_search_does_not_collapse():
    """Below the threshold auto returns the better by J of insertion's plan and cold PyVRP's (seed
    s, the same work limit: the search beat the construction, so no continuation follows),
    labelled auto."""
    from models.planners.insertion import CheapestInsertionPlanner

    instance = mission(30, 3, 4)
    small = AutoPlanner(large_targets=31, iterations=200)
    plan = small.solve(instance, 30.0, 3)
    assert plan.planner == "auto"
    assert isinstance(small.choose(instance), PyVRPPlanner)
    assert violations(instance, plan) == []

    def j(p):
        return evaluate(instance, p).objective

    start = CheapestInsertionPlanner().solve(instance, 30.0, 3)
    cold = PyVRPPlanner(max_iterations=200).solve(instance, 30.0, 3)
    assert j(cold) > j(start)
    assert plan.routes == cold.routes
    large = AutoPlanner(large_targets=30, whole_targets=0)
    assert isinstance(large.choose(instance), DecomposePlanner)


@pytest.mark.slow
def test_progress_reports_every_round_with_a_j_that_never_drops():
    """on_progress hears the construction, then each round and the exchange, with the plan's J (never
    lower than before), and the last J reported is the returned plan's."""
    instance = mission(120, 6, 3)
    heard: list[tuple[str, float]] = []
    planner = DecomposePlanner(rounds=3, on_progress=lambda phase, best: heard.append((phase, best)))
    plan = planner.solve(instance, 30.0, seed=0)
    assert [phase for phase, _ in heard] == ["construction", "round 1", "round 2", "exchange"]
    objectives = [best for _, best in heard]
    assert objectives == sorted(objectives)
    assert objectives[-1] == pytest.approx(evaluate(instance, plan).objective)


def test_auto_hands_progress_to_decompose():
    """auto forwards on_progress to the decomposition planner it picks for a large mission."""
    heard: list[str] = []
    chosen = AutoPlanner(large_targets=10, whole_targets=0, on_progress=lambda phase, best: heard.append(phase)).choose(
        mission(20, 2, 0)
    )
    assert isinstance(chosen, DecomposePlanner) and chosen.on_progress is not None
    chosen.on_progress("construction", 1.0)
    assert heard == ["construction"]
