"""Spec tests of ``auto``'s worst cases: it never collapses below its cheap construction."""

from __future__ import annotations

import pytest

from models.generate import regime_set
from models.io import read_chao
from models.planners import get_planner
from models.planners.auto import AutoPlanner
from models.planners.insertion import CheapestInsertionPlanner
from models.problem import Plan, evaluate, violations


@pytest.mark.slow
def test_p4_3_b_reaches_its_best_known_38_at_a_short_budget(chao_dir):
    """Chao TOP p4.3.b (alpha = 0, 3 UAVs, tmax 20), where cold PyVRP collected 12 at 3 s: auto reaches
    the best known 38 (bks.csv) in 1 s, feasible."""
    instance = read_chao(chao_dir / "instances" / "p4.3.b.txt")
    plan = get_planner("auto").solve(instance, 1.0, 0)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).prize == 38


@pytest.mark.parametrize("regime", ["paper", "light", "alpha0"])
def test_auto_is_never_below_insertion(regime):
    """On a small mission of every regime, auto's J is at least insertion's (its construction and fallback)."""
    instance = regime_set(regime, 60, 4, 1, seed=11)[0]
    auto = AutoPlanner(iterations=100).solve(instance, 20.0, 0)
    alone = CheapestInsertionPlanner().solve(instance, 20.0, 0)
    assert violations(instance, auto) == []
    assert evaluate(instance, auto).objective >= evaluate(instance, alone).objective - 1e-9


def test_auto_is_the_same_plan_for_a_seed_when_its_work_limit_binds():
    """With PyVRP's iterations set and the clock not binding, the same seed gives the same plan."""
    instance = regime_set("alpha0", 40, 3, 1, seed=5)[0]
    planner = AutoPlanner(iterations=100)
    assert planner.solve(instance, 20.0, 7).routes == planner.solve(instance, 20.0, 7).routes


def test_auto_options_are_checked():
    """A construction share outside (0, 1) is refused with the field's name."""
    with pytest.raises(ValueError, match="construction_share must be in"):
        AutoPlanner(construction_share=1.0)


@pytest.mark.slow
def test_a_range_bound_mission_pyvrp_serves_fully_is_fully_served_by_auto():
    """Light demands (the range binds, not the payload), 300 targets, 10 UAVs: PyVRP serves all 300,
    and so does auto, feasibly."""
    from models.planners.pyvrp_planner import PyVRPPlanner

    instance = regime_set("light", 300, 10, 1, seed=3)[0]
    assert evaluate(instance, PyVRPPlanner(max_iterations=300).solve(instance, 30.0, 0)).served == 300
    plan = AutoPlanner(iterations=300).solve(instance, 30.0, 0)
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).served == 300


def test_only_untimed_prize_only_range_bound_missions_count_as_the_chao_kind(chao_dir):
    """The Chao files are prize-only and range-bound; a mission with a distance cost, one whose
    payload binds, or a timed one is not."""
    from dataclasses import replace

    from models.planners.auto import prize_only_range_bound

    chao = read_chao(chao_dir / "instances" / "p4.3.b.txt")
    assert prize_only_range_bound(chao)
    assert not prize_only_range_bound(replace(chao, alpha=0.01))
    assert prize_only_range_bound(regime_set("alpha0", 60, 4, 1, seed=11)[0])  # demand 6.1 of capacity 6.6
    assert not prize_only_range_bound(regime_set("alpha0", 120, 4, 1, seed=11)[0])  # the payload binds
    assert not prize_only_range_bound(regime_set("light", 60, 4, 1, seed=11)[0])  # alpha = 0.01
    timed = regime_set("sar", 40, 3, 1, seed=11)[0]
    assert not prize_only_range_bound(replace(timed, alpha=0.0, capacity=timed.capacity * 1e6))


def _searches(monkeypatch, answer=None, floors=None) -> list[tuple[int | None, int | None, float | None, bool]]:
    """Record each PyVRP search auto starts (restart_after, max_perturbations, max_penalty,
    warm-started) and answer it with ``answer(instance)`` (by default an empty plan, so that the
    construction's plan is the one returned); ``floors``, a list, collects each search's floor."""
    from models.planners.pyvrp_planner import PyVRPPlanner
    from models.problem import Plan

    started: list[tuple[int | None, int | None, float | None, bool]] = []
    started_floors: list[Plan | None] = [] if floors is None else floors

    def solve(self, instance, time_limit, seed, initial=None, floor=None, pool=None):
        started.append((self.restart_after, self.max_perturbations, self.max_penalty, initial is not None))
        started_floors.append(floor)
        return Plan.empty(instance, self.name, 0.0) if answer is None else answer(instance)

    monkeypatch.setattr(PyVRPPlanner, "solve", solve)
    return started


def test_a_chao_kind_mission_gets_restarts_and_a_strict_second_search(monkeypatch, chao_dir):
    """On a prize-only, range-bound mission auto runs a cold search with restarts and larger
    perturbations, a cold search with the same and the higher penalty cap, then the warm
    continuation with the restarts and perturbations."""
    started = _searches(monkeypatch)
    instance = read_chao(chao_dir / "instances" / "p4.3.b.txt")
    plan = AutoPlanner(restart_after=700, max_perturbations=40, strict_penalty=3e6).solve(instance, 2.0, 0)
    assert started == [(700, 40, None, False), (700, 40, 3e6, False), (700, 40, None, True)]
    assert plan.routes == CheapestInsertionPlanner().solve(instance, 2.0, 0).routes
    assert AutoPlanner().max_perturbations == 50  # the shipped setting (docs/benchmarks.md)


def test_the_continuation_in_parts_is_warm_started_part_after_part(monkeypatch, chao_dir):
    """With ``pack_rounds`` = 2 the continuation runs twice, each part warm-started (and each
    followed by a recombination); without the recombination it is one part whatever the rounds."""
    started = _searches(monkeypatch)
    instance = read_chao(chao_dir / "instances" / "p4.3.b.txt")
    AutoPlanner(pack_rounds=2).solve(instance, 2.0, 0)
    assert [search[3] for search in started] == [False, False, True, True]
    started.clear()
    AutoPlanner(pack_rounds=2, pack_share=None).solve(instance, 2.0, 0)
    assert [search[3] for search in started] == [False, False, True]


def test_the_larger_perturbations_wait_for_long_routes(monkeypatch, chao_dir):
    """Below ``perturb_from`` targets per UAV (p4.3.b: 98 targets, 3 UAVs, about 33 each) the
    searches keep PyVRP's perturbations, and get the larger ones from there on."""
    started = _searches(monkeypatch)
    instance = read_chao(chao_dir / "instances" / "p4.3.b.txt")
    AutoPlanner(perturb_from=40.0).solve(instance, 2.0, 0)
    assert [search[1] for search in started] == [None, None, None]
    started.clear()
    AutoPlanner(perturb_from=30.0).solve(instance, 2.0, 0)
    assert [search[1] for search in started] == [50, 50, 50]


@pytest.mark.parametrize("regime", ["paper", "light", "alpha0"])
def test_other_missions_keep_pyvrps_own_settings(monkeypatch, regime):
    """Elsewhere (here alpha = 0.01, or alpha = 0 with a payload that binds: 120 targets, 4 UAVs)
    auto runs one cold search with PyVRP's settings and the construction's plan as its floor; a
    search that returns no better than the construction has collapsed, and the warm continuation
    (PyVRP's settings too) goes on from the better plan."""
    floors = []
    started = _searches(monkeypatch, floors=floors)
    instance = regime_set(regime, 120, 4, 1, seed=11)[0]
    AutoPlanner().solve(instance, 2.0, 0)
    assert started == [(None, None, None, False), (None, None, None, True)]
    construction = CheapestInsertionPlanner().solve(instance, 2.0, 0)
    assert floors[0].routes == construction.routes
    assert floors[1] is None


def test_a_search_that_beats_the_construction_keeps_the_whole_time(monkeypatch):
    """Off the Chao kind, a cold search whose plan beats the construction's is the last search: no
    continuation splits the time, and its plan is returned."""
    from models.planners.pyvrp_planner import PyVRPPlanner

    instance = regime_set("paper", 60, 3, 1, seed=5)[0]
    better = PyVRPPlanner().solve(instance, 1.0, 0)  # before the patch: the real search
    construction = CheapestInsertionPlanner().solve(instance, 1.0, 0)
    assert evaluate(instance, better).objective > evaluate(instance, construction).objective
    started = _searches(monkeypatch, lambda _: better)
    plan = AutoPlanner().solve(instance, 4.0, 0)
    assert started == [(None, None, None, False)]
    assert plan.routes == better.routes


def test_pyvrp_gets_the_restarts_and_the_penalty_cap_it_is_given():
    """PyVRPPlanner's restart_after, max_penalty and max_perturbations reach PyVRP's SolveParams;
    unset, PyVRP's own defaults are used (the ``pyvrp`` reference keeps them)."""
    import pyvrp

    from models.planners.pyvrp_planner import PyVRPPlanner

    params = PyVRPPlanner(restart_after=1000, max_penalty=1e7, max_perturbations=50)._params(pyvrp)
    assert params.ils.num_iters_no_improvement == 1000
    assert params.penalty.max_penalty == 1e7
    assert params.perturbation.max_perturbations == 50
    assert params.perturbation.min_perturbations == pyvrp.SolveParams().perturbation.min_perturbations
    assert PyVRPPlanner()._params(pyvrp) == pyvrp.SolveParams()
    assert get_planner("pyvrp")._params(pyvrp) == pyvrp.SolveParams()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"restart_after": 0}, "restart_after must be >= 1"),
        ({"max_perturbations": 0}, "max_perturbations must be >= 1"),
        ({"perturb_from": -1.0}, "perturb_from must be >= 0"),
        ({"strict_penalty": 0.0}, "strict_penalty must be positive"),
        ({"strict_penalty": float("inf")}, "strict_penalty must be positive"),
        ({"pack_share": 0.5}, "pack_share must be in"),
        ({"pack_rounds": 0}, "pack_rounds must be >= 1"),
        ({"exchange_share": 0.5}, "exchange_share must be in"),
        ({"exchange_share": -0.1}, "exchange_share must be in"),
        ({"relay_share": 1.0}, "relay_share must be in"),
        ({"relay_share": 0.0}, "relay_share must be in"),
    ],
)
def test_auto_search_options_are_checked(options, message):
    """Restarts after fewer than one iteration, or a penalty cap that is not positive and finite, are refused."""
    with pytest.raises(ValueError, match=message):
        AutoPlanner(**options)


@pytest.mark.parametrize("regime", ["paper", "alpha0"])
def test_the_exchange_phase_raises_j_where_the_payload_binds(monkeypatch, regime):
    """On a small payload-bound mission auto ends with the exchange phase on its chosen plan: J never
    lower than the same search without it (the work limit binds: the same searches), the plan feasible."""
    import models.planners.exchange as exchange_module

    calls: list[int] = []
    real = exchange_module.exchange

    def spy(instance, routes, stop_at):
        calls.append(len(routes))
        return real(instance, routes, stop_at)

    monkeypatch.setattr(exchange_module, "exchange", spy)
    instance = regime_set(regime, 150, 4, 1, seed=13)[0]
    assert instance.demand.sum() > instance.capacity.sum()  # the payload binds
    without = AutoPlanner(iterations=150, exchange_share=None).solve(instance, 20.0, 0)
    assert calls == []
    plan = AutoPlanner(iterations=150, relay_share=None).solve(instance, 20.0, 0)
    assert calls == [4]
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).objective >= evaluate(instance, without).objective - 1e-9


def test_the_relay_where_only_prizes_count_and_the_payload_binds(monkeypatch):
    """alpha = 0, payload-bound: the cold search's plan is exchanged, PyVRP goes on warm-started from
    the exchanged plan, and the final plan is exchanged again; feasible, J at least the exchanged
    cold plan's (the continuation never returns worse than its warm start)."""
    import models.planners.exchange as exchange_module
    import models.planners.pyvrp_planner as pyvrp_module

    exchanged: list[float] = []
    warm: list[bool] = []
    real_exchange, real_solve = exchange_module.exchange, pyvrp_module.PyVRPPlanner.solve

    def spy_exchange(instance, routes, stop_at):
        out = real_exchange(instance, routes, stop_at)
        exchanged.append(evaluate(instance, Plan(out)).objective)
        return out

    def spy_solve(self, instance, time_limit, seed, initial=None, floor=None, pool=None):
        warm.append(initial is not None)
        return real_solve(self, instance, time_limit, seed, initial=initial, floor=floor, pool=pool)

    monkeypatch.setattr(exchange_module, "exchange", spy_exchange)
    monkeypatch.setattr(pyvrp_module.PyVRPPlanner, "solve", spy_solve)
    instance = regime_set("alpha0", 150, 4, 1, seed=13)[0]
    assert instance.alpha == 0 and instance.demand.sum() > instance.capacity.sum()
    plan = AutoPlanner(iterations=150).solve(instance, 20.0, 0)
    assert warm == [False, True]  # the cold search, then the warm continuation
    assert len(exchanged) == 2
    assert violations(instance, plan) == []
    assert evaluate(instance, plan).objective >= exchanged[0] - 1e-9


def test_no_exchange_phase_where_the_range_binds(monkeypatch):
    """Light demands (the payload cannot bind): the exchange found nothing there, and auto skips it."""
    import models.planners.exchange as exchange_module

    calls: list[int] = []
    monkeypatch.setattr(exchange_module, "exchange", lambda instance, routes, stop_at: calls.append(1) or routes)
    instance = regime_set("light", 60, 4, 1, seed=13)[0]
    AutoPlanner(iterations=50).solve(instance, 20.0, 0)
    assert calls == []
