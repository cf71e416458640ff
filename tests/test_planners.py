"""Every registered planner: feasible plans within the time limit, and the same plan for the same seed."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.generate import GeneratorConfig, generate, generate_set
from models.planners import get_planner, planner_names
from models.planners.allocation import KMeansAllocator, RandomAllocator
from models.planners.alns_router import ALNSRouter
from models.planners.hierarchical import AllocateThenRoute
from models.planners.ortools_router import ORToolsRouter
from models.planners.pyvrp_planner import PyVRPPlanner
from models.problem import Instance, evaluate, violations

CLASSICAL = ["random+alns", "random+ortools", "kmeans+alns", "kmeans+ortools", "pyvrp"]
#: What a planner may overrun its limit by inside one process (imports and model building are counted).
OVERRUN_S = 0.5


def test_registry_holds_the_factorial_design():
    """The paper's classical factorial combinations and PyVRP are registered by name."""
    assert set(CLASSICAL) <= set(planner_names())
    assert [get_planner(name).name for name in CLASSICAL] == CLASSICAL
    with pytest.raises(KeyError, match="unknown planner 'nope'"):
        get_planner("nope")


@st.composite
def small_instances(draw) -> Instance:
    """Random instances up to 25 targets and 3 UAVs, with tight and loose capacities and ranges."""
    n = draw(st.integers(0, 25))
    k = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    same_base = draw(st.booleans())
    return Instance(
        depot=rng.uniform(0, 1, 2),
        xy=rng.uniform(0, 1, (n, 2)),
        prize=rng.uniform(0, 2, n),
        demand=rng.uniform(0, 0.5, n),
        capacity=rng.uniform(0.05, 3, k),
        range=rng.uniform(0, 3, k),
        start=None if same_base else rng.uniform(0, 1, (k, 2)),
        end=None if same_base else rng.uniform(0, 1, (k, 2)),
        alpha=draw(st.sampled_from([0.0, 0.01, 0.5])),
        beta=0.1,
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", CLASSICAL)
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(instance=small_instances())
def test_plans_are_feasible_and_on_time(name, instance):
    """On any instance, a planner's plan breaks no constraint and comes within its time limit."""
    planner = get_planner(name)
    limit = 0.3
    start = time.perf_counter()
    plan = planner.solve(instance, limit, seed=1)
    elapsed = time.perf_counter() - start
    assert violations(instance, plan) == []
    assert elapsed <= limit + OVERRUN_S
    assert plan.planner == name


@pytest.mark.slow
@pytest.mark.parametrize("name", CLASSICAL)
def test_paper_scale_plan_is_feasible_and_serves_targets(name):
    """At N = 200, K = 6 every planner returns a feasible plan that serves a good share of targets."""
    instance = generate_set(GeneratorConfig(num_targets=200, num_uavs=6), 1)[0]
    start = time.perf_counter()
    plan = get_planner(name).solve(instance, 2.0, seed=0)
    assert time.perf_counter() - start <= 2.0 + OVERRUN_S
    assert violations(instance, plan) == []
    ev = evaluate(instance, plan)
    # Ranges of 1.5-2.5 in the unit square let even a random allocation serve > 10% of 200 targets.
    assert ev.served > 20 and ev.objective > 10


DETERMINISTIC = {
    "random+alns": AllocateThenRoute(RandomAllocator(), ALNSRouter(max_iterations=150)),
    "kmeans+alns": AllocateThenRoute(KMeansAllocator(), ALNSRouter(max_iterations=150)),
    "kmeans+ortools": AllocateThenRoute(KMeansAllocator(), ORToolsRouter(max_solutions=30)),
    "pyvrp": PyVRPPlanner(max_iterations=300),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DETERMINISTIC))
def test_same_seed_same_plan(name):
    """With the work limit binding before the clock, the same seed gives the same plan."""
    instance = generate_set(GeneratorConfig(num_targets=80, num_uavs=6), 1, seed=7)[0]
    planner = DETERMINISTIC[name]
    first = planner.solve(instance, 30.0, seed=5)
    second = planner.solve(instance, 30.0, seed=5)
    assert first.routes == second.routes
    assert violations(instance, first) == []


@pytest.mark.slow
def test_different_seeds_give_different_random_allocations():
    """The seed drives the random allocator: two seeds, two different plans."""
    instance = generate_set(GeneratorConfig(num_targets=80, num_uavs=6), 1)[0]
    planner = DETERMINISTIC["random+alns"]
    assert planner.solve(instance, 30.0, seed=1).routes != planner.solve(instance, 30.0, seed=2).routes


@pytest.mark.slow
def test_classical_planners_never_import_torch():
    """Only the learned planners load torch: the registry and a classical solve leave it unimported."""
    import subprocess
    import sys

    code = (
        "import sys; from models.planners import get_planner; from models.generate import *; "
        "inst = generate_set(GeneratorConfig(num_targets=30, num_uavs=2), 1)[0]; "
        "get_planner('kmeans+ortools').solve(inst, 0.3, 0); import app.cli; "
        "sys.exit('torch' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_planner_options_set_dataclass_fields_and_label_the_planner():
    """``NAME:key=value:...`` converts each value to the field's type; the whole string becomes the label."""
    planner = get_planner("mcts+trans:simulations=40:value_pomo=true:c_puct=0.5")
    assert (planner.simulations, planner.value_pomo, planner.c_puct) == (40, True, 0.5)
    assert planner.name == "mcts+trans:simulations=40:value_pomo=true:c_puct=0.5"


def test_an_option_that_may_be_unset_takes_none_and_an_unset_one_takes_its_declared_type():
    """``auto:pack_share=none`` turns the recombination off; ``pyvrp:restart_after=500`` sets a field
    that is None by default to the int it is declared as; a field that cannot be None refuses it."""
    assert get_planner("auto:pack_share=none:strict_penalty=none").pack_share is None
    restart = get_planner("pyvrp:restart_after=500").restart_after
    assert restart == 500 and isinstance(restart, int)
    with pytest.raises(ValueError, match="'construction_share'"):
        get_planner("auto:construction_share=none")


@pytest.mark.parametrize(
    ("spec", "message"),
    [("mcts+trans:sims=40", "options: allocator_weights, c_puct"), ("mcts+trans:simulations=many", "'simulations'"),
     ("mcts+trans:value_pomo=maybe", "'value_pomo'"), ("mcts+trans:simulations", "bad planner option")],
)  # fmt: skip
def test_bad_planner_options_are_named(spec, message):
    with pytest.raises(ValueError, match=message):
        get_planner(spec)


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["kmeans+trans:polish=0.5", "greedy+trans:polish=0.5", "mcts+trans:polish=0.3",
                                  "kmeans+ortools:polish=0.4"])  # fmt: skip
def test_polishing_keeps_a_plan_feasible_and_no_worse_than_the_planners_own(spec):
    """``polish``: the planner's own plan in the rest of the limit, then models.search.polish; feasible, labelled with
    the whole name and, for the deterministic network planners, at least as good as without it."""
    inst = generate(GeneratorConfig(num_targets=40, num_uavs=3), np.random.default_rng(11))
    polished = get_planner(spec).solve(inst, 2.0, 0)
    assert not violations(inst, polished) and polished.planner == spec
    own = get_planner(spec.partition(":")[0] + ":polish=0").solve(inst, 2.0, 0)
    if spec.startswith(("kmeans+trans", "greedy+trans")):  # deterministic networks: the very plan polished
        assert evaluate(inst, polished).objective >= evaluate(inst, own).objective - 1e-9


def test_allocate_then_route_takes_its_own_and_its_routers_options():
    """``kmeans+trans:samples=16:polish=0.2``: samples is the router's, polish the planner's; both are checked."""
    planner = get_planner("kmeans+trans:samples=16:polish=0.2")
    assert (planner.router.samples, planner.polish, planner.name) == (16, 0.2, "kmeans+trans:samples=16:polish=0.2")
    with pytest.raises(ValueError, match=r"options: .*polish"):
        get_planner("kmeans+trans:bogus=1")
    with pytest.raises(ValueError, match=r"polish must lie in \[0, 1\)"):
        get_planner("kmeans+trans:polish=1")
    assert get_planner("mcts+trans:polish=0.25").polish == 0.25


@pytest.mark.parametrize(
    ("name", "share"),
    [("mcts+trans", 0.3), ("mcts+trans-greedy", 0.3), ("mcts+trans-nocurr", 0.3), ("mcts+trans-nova", 0.3),
     ("greedy+trans", 0.5), ("insertion+trans", 0.5), ("kmeans+trans", 0.0), ("kmeans+trans-greedy", 0.0),
     ("random+trans", 0.0)],
)  # fmt: skip
def test_the_learned_allocation_planners_polish_by_default_and_allocate_then_route_does_not(name, share):
    """Polishing is on where it measured better (docs/benchmarks.md); ``<allocation>+<router>`` keeps measuring
    the network's own decoding, and ``:polish=0`` gives any planner's plain form."""
    assert get_planner(name).polish == share
    assert get_planner(f"{name}:polish=0").polish == 0.0
