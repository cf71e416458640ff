"""``auto``: the default planner, built so that no kind of mission makes it collapse.

Small missions (below ``large_targets`` targets) get a portfolio run in turn:

1. **Construction**: greedy cheapest insertion by the gain in J
   (:class:`~models.planners.insertion.CheapestInsertionPlanner`; milliseconds at N = 100).
2. **Cold search**: PyVRP on the whole mission from its own start (a random solution improved by
   one local search), with PyVRP's own settings, for the whole time, with the construction's plan
   as its floor (``floor`` of :meth:`~models.planners.pyvrp_planner.PyVRPPlanner.solve`): if
   halfway through it has found nothing better in PyVRP's cost, it has collapsed and stops there.
   On a prize-only mission whose payload cannot bind (alpha = 0, untimed: the Chao files;
   :func:`prize_only_range_bound`) two cold searches instead, each a third of the time: one that
   goes back to its best solution after ``restart_after`` iterations without a new one (and, with
   at least ``perturb_from`` targets per UAV, perturbs up to ``max_perturbations`` clients at a
   time), and one with the same whose penalty on excess distance may grow to ``strict_penalty``
   (PyVRP's cap is 1e5).
3. **Continuation**, after a collapse (always on such a prize-only mission): PyVRP again (with the
   restarts on such a mission), warm-started (``initial``) from the best plan so far by J, for the
   time left.
   On such a prize-only mission every search also hands each feasible route it visits to a pool
   (:class:`~models.search.set_packing.RoutePool`), and before the continuation and at the end
   the best plan made of the pool's routes (:func:`~models.search.set_packing.pack_routes`, at
   most ``pack_share`` of the time each) joins the candidates: the continuation starts from it
   when it is the best.
4. **Choice**: the best plan by the exact objective J (Eq. (1), balance term included, which
   PyVRP does not see).

Why: cold PyVRP collapses on tight prize-dominated missions. On Chao TOP ``p4.3.b`` (alpha = 0,
three UAVs, tmax 20) it collects 12 at 3 s where insertion alone collects the best known 38: its
penalty search never gets back to the few feasible tours. Warm-started from insertion's plan it
keeps a feasible solution and returns 38. But warm-starting the whole search from insertion's
plan lowered J on the paper's missions (N = 200, K = 6, 5 s: below cold PyVRP on 3 of 3, sum
414.5 against 417.6), while the cold half followed by a warm continuation from the better plan
was not (418.8) and kept 38 on p4.3.b. Figures: docs/benchmarks.md ("A default planner that
never collapses"). On five paper missions at 10 s (N = 200, K = 6) that half-and-half split
trailed PyVRP run for the whole time (J summed 704.90 against 705.86, behind on 4 of 5): where the
cold search does not collapse the continuation only takes time from it, so it now runs only after
a collapse, and auto is then PyVRP itself with the same seed plus the construction as a safety net
(session 7, the same five missions: 706.06 against 706.29, level on 3 with the same plans; a
timed case, three ``sar`` missions at 10 s, decayed prize 292.82 against 292.16 for the split in
the same conditions; docs/benchmarks.md, "The continuation only after a collapse").

Why the restarts and the strict search: on the 47 Chao files where auto (one cold search, one
continuation, PyVRP's own settings) missed the best known value at 10 s, the best known value was
matched on 3 (mean gap 1.10 %); with restarts after 1,000 iterations on 15 (0.70 %); with a penalty
cap of 1e7 alone on 14 (1.30 %: far better on some files, far worse on others); with both searches
as above on 15 (0.62 %). Restarts after 300, 500 and 3,000 iterations matched 14, 11 and 6. (One
run each, 2-core machine, two files at a time; figures in docs/benchmarks.md.) Elsewhere both
cost J (five missions each, one run, the sum of J with PyVRP's settings / with the restarts and
the strict search / ``pyvrp``): ``alpha0`` N = 300, K = 6, 5 s 746.05 / 744.56 / 744.33;
``paper`` N = 200, K = 6, 10 s 712.94 / 711.09 / 711.93; ``light`` N = 200 at 10 s and N = 300 at
5 s, K = 6, 2234.30 / 2231.39 / 2231.27. Where alpha > 0 the prize weight is 1 / alpha, and a
route too long never pays. Perturbations of up to 50 clients (PyVRP's default 25): on the 48 files
the searches above missed in an all-files run, rerun alike, the best known value matched on 21
(mean gap 0.46 %) against 10 (0.61 %) without them, 9 (0.71 %) with up to 100; on all 387 files
350 matched against 337, mean gap 0.114 % against 0.146 %. But on one ``alpha0`` mission of 100
targets and 6 UAVs (17 a UAV) they lost 0.8 % in two runs of three (90.59 and 90.67 against
91.33), so they apply from 20 targets per UAV: on the Chao files, composed from the two all-files
runs, 348 matched, mean gap 0.117 % (docs/benchmarks.md).

Why the recombination (session 8): the searches' trajectories differ from file to file in which
routes they get right (of the 84 files missed in some all-files run, 69 were matched in another),
and a plan of routes from different solutions is what no single trajectory returns. On the 79
Chao files some all-files run had missed (10 s, one run each, two files at a time, the same
session), the best known value was matched on 61 with it and 47 without (better on 21 files,
worse on 1; prize summed 77,595 against 77,533); on all 387 files on 362, mean gap 0.10 %.

Where the payload binds on a small mission, the chosen plan ends with the exchange phase of
``decompose`` (:func:`models.planners.exchange.exchange`): insert and swap moves of unserved
targets, which PyVRP does not make. Run on the same plans, it raised J by 0.8-2.1 on five
``alpha0`` missions of N = 300, K = 6 (J about 147) and by up to 0.5 on five ``paper`` missions of
N = 200, and found nothing where the range binds (the Chao files). It runs in the margin that
PyVRP keeps at the end of its search anyway (the exchange needs 0.5-140 ms at N = 100-300), not
in time taken from the search: PyVRP's iterated local search is the same, iteration for
iteration, for a seed, so a search cut 3 % short (session 9) was ``pyvrp`` stopped early, and lost
to it where the trajectory still improved in its last 3 % (``alpha0`` N = 300 mission 002, 142.20
against 142.26; ``paper`` N = 200, behind on 2 of 5). With the search's full time, ahead on 5 of 5
at both sizes in the same run (session 10, docs/benchmarks.md).
Last, in what is left of that margin, served targets move between routes while J rises
(:func:`models.search.moves.relocate`: its balance term, which PyVRP does not see; untimed
missions): 1-13 ms at N = 100-300, and J 4e-5 to 1.1e-3 higher where the payload does not bind (the
UAVs' loads are free to even out; nothing where it binds, the UAVs being full).
Where, besides, only prizes count (alpha = 0) the searches are a relay (``relay_share``): the cold
search for 60 % of their time, the exchange on its plan, PyVRP warm-started from the exchanged plan
for the rest, the exchange again. On ten ``alpha0`` missions of N = 300 and ten of N = 200, K = 6,
5 s (in-process, two at a time) J summed 1471.96 against 1468.49 and 1390.38 against 1386.46 for
one search (+0.24 %, +0.28 %; better on 5 and 7 of the 10). On ``paper`` missions (alpha = 0.01)
the same relay gained nothing (eight of N = 200 at 10 s, 1116.00 against 1116.05), so they keep
one search.

Large missions (from ``large_targets`` on) go to the decomposition planner
(:mod:`models.planners.decompose`) when the fleet's payload binds (the targets' demands add up
to more than the fleet's capacity: the paper's regime), since PyVRP on the whole mission stalls
there (measured at N = 500-10000, docs/benchmarks.md, "Large missions"). When the payload cannot
bind, the range does, every UAV serves many targets, and the decomposition's groups of
neighbouring routes lose to PyVRP on the whole mission: with demands ten times lighter, J at
0.991x of PyVRP at N = 1000, K = 20, 10 s and 0.968-0.974x at N = 3000, K = 40, 30 s (0.90-0.93x
before ``decompose`` learnt to offer unserved targets to full groups). Such missions up to
``whole_targets`` targets (the largest size measured) go to PyVRP on the whole mission.
Insertion is no safety net on large missions: at N = 3000, K = 40 it takes about 9 s and reaches
J 975 where decompose reaches about 1110.

On a timed mission (``instance.timing`` set) every member plans with the time (PyVRP with windows,
hover times, endurance and value tiers, :mod:`models.planners.pyvrp_timing`); each plan of the
portfolio is made feasible by the timing rule (:func:`models.repair.repair_routes`, which keeps a
feasible plan as it is) before it is warm start or candidate, and the choice is by the exact
decayed J (:func:`models.problem.evaluate`). Measured at 10 s: a mean gap of 0.28 % to the optima on
12 TOPTW files with one UAV (as pyvrp), and +4.47 % decayed prize on 3 ``sar`` missions (N = 100,
K = 6) over auto planning without the survival curves, both scored with them (+4.44 % before the
continuation waited for a collapse; commands in :mod:`models.planners.pyvrp_planner`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from ..problem import Instance, Plan, evaluate, violations
from ..repair import repair_routes
from .base import Deadline, Planner, payload_binds

__all__ = ["AutoPlanner", "payload_binds", "prize_only_range_bound"]

#: A PyVRP search is not started with less than this many seconds left.
_MIN_SEARCH_S = 0.05
#: Share of the time limit held back from the last search for the choice and the margins of two
#: PyVRP runs (measured on a loaded machine: one run ended 0.04 s past a 5 s limit without it).
_MARGIN_SHARE = 0.02
#: Share of the time limit left after the exchange phase (it checks the clock after each target; the
#: search before it ends 3 % of the time and 0.02 s early, PyVRP's own margin).
_EXCHANGE_MARGIN_SHARE = 0.01


def prize_only_range_bound(instance: Instance) -> bool:
    """Whether ``instance`` is untimed, prize-only (alpha = 0) and its payload cannot bind
    (:func:`payload_binds`): the team orienteering problem of the Chao files, where only the range
    limits the plan and PyVRP's prizes are worth about a thousand ranges each
    (:func:`~models.planners.pyvrp_planner._prize_weight`), so that a route slightly too long pays
    under PyVRP's own cap on the penalty."""
    return instance.timing is None and instance.alpha == 0 and not payload_binds(instance)


@dataclass(frozen=True)
class AutoPlanner:
    """Insertion, then PyVRP (warm-started again after a collapse) for small missions, decomposition for large ones.

    Parameters
    ----------
    name
        Registry name of the planner.
    large_targets
        Missions with at least this many targets go to ``decompose``; smaller ones to the
        insertion + PyVRP portfolio. Must be >= 1.
    whole_targets
        Large missions whose payload cannot bind (total demand within the fleet's total capacity)
        go to PyVRP on the whole mission up to this many targets, to ``decompose`` above. Must be >= 0.
    restart_after
        On a prize-only, range-bound mission (:func:`prize_only_range_bound`), the searches'
        iterations without a new best after which PyVRP's iterated local search goes back to its
        best solution
        (:attr:`~models.planners.pyvrp_planner.PyVRPPlanner.restart_after`); ``None``: PyVRP's default.
    max_perturbations
        On such a mission with at least ``perturb_from`` targets per UAV (long routes), the most
        clients one perturbation of the searches' iterated local search removes or inserts
        (:attr:`~models.planners.pyvrp_planner.PyVRPPlanner.max_perturbations`); ``None``, or
        fewer targets per UAV: PyVRP's default (25).
    perturb_from
        Targets per UAV (N / K) from which ``max_perturbations`` applies. Must be >= 0.
    strict_penalty
        On such a mission, the cap on PyVRP's penalty per unit of excess distance or load of a
        second cold search (:attr:`~models.planners.pyvrp_planner.PyVRPPlanner.max_penalty`);
        ``None``: no second cold search.
    pack_share
        On such a mission, the most of the time limit each of the two recombinations of the
        searches' routes takes (:func:`~models.search.set_packing.pack_routes`: the best plan made
        of routes the searches visited, once before the continuation and once at the end), in
        (0, 0.5); ``None``: no recombination.
    pack_rounds
        On such a mission, the parts the continuation is cut into, each warm-started from the best
        plan so far and followed by a recombination (1: one continuation, recombined at the end).
    exchange_share
        On a small mission whose payload binds (:func:`payload_binds`), the exchange phase at the
        end: insert and swap moves of unserved targets over the chosen plan
        (:func:`~models.planners.exchange.exchange`, as ``decompose`` ends). It runs in the margin
        PyVRP's search leaves at its end, plus this share of the time limit taken from the
        searches, in [0, 0.5); ``None``: no exchange. Elsewhere (the range binds) it found nothing
        to gain.
    relay_share
        On a small mission whose payload binds and where only prizes count (alpha = 0, untimed), the
        cold search's share of the searches' time: its plan then goes through the exchange phase and
        PyVRP goes on from the exchanged plan (``initial``) for the rest, before the final exchange,
        in (0, 1); ``None`` (or ``exchange_share`` None): one search for the whole time.
    construction_share
        Most of the time limit the insertion construction of a small mission may take, in
        (0, 1); it stops early with a feasible partial plan (it needs 0.01 s at N = 100).
    iterations
        PyVRP's iterated-local-search iterations on a small mission (its work limit: with the clock
        not binding, the plan is the same for a seed); ``None``: the clock alone stops it.
    workers
        Worker processes of ``decompose`` (see
        :class:`~models.planners.decompose.DecomposePlanner`). Must be >= 1.
    on_progress
        Handed to ``decompose`` (its phase and objective after every round).
    """

    name: str = "auto"
    large_targets: int = 500
    whole_targets: int = 3000
    construction_share: float = 0.2
    restart_after: int | None = 1000
    max_perturbations: int | None = 50
    perturb_from: float = 20.0
    strict_penalty: float | None = 1e7
    pack_share: float | None = 0.05
    pack_rounds: int = 1
    exchange_share: float | None = 0.0
    relay_share: float | None = 0.6
    iterations: int | None = None
    workers: int = 1
    on_progress: Callable[[str, float | None], None] | None = None

    def __post_init__(self) -> None:
        if self.large_targets < 1:
            raise ValueError("large_targets must be >= 1.")
        if self.whole_targets < 0:
            raise ValueError("whole_targets must be >= 0.")
        if not 0 < self.construction_share < 1:
            raise ValueError("construction_share must be in (0, 1).")
        if self.workers < 1:
            raise ValueError("workers must be >= 1.")
        if self.restart_after is not None and self.restart_after < 1:
            raise ValueError("restart_after must be >= 1 (or None).")
        if self.max_perturbations is not None and self.max_perturbations < 1:
            raise ValueError("max_perturbations must be >= 1 (or None).")
        if not (math.isfinite(self.perturb_from) and self.perturb_from >= 0):
            raise ValueError("perturb_from must be >= 0 and finite.")
        if self.strict_penalty is not None and not (math.isfinite(self.strict_penalty) and self.strict_penalty > 0):
            raise ValueError("strict_penalty must be positive and finite (or None).")
        if self.pack_share is not None and not 0 < self.pack_share < 0.5:
            raise ValueError("pack_share must be in (0, 0.5) (or None).")
        if self.pack_rounds < 1:
            raise ValueError("pack_rounds must be >= 1.")
        if self.exchange_share is not None and not 0 <= self.exchange_share < 0.5:
            raise ValueError("exchange_share must be in [0, 0.5) (or None).")
        if self.relay_share is not None and not 0 < self.relay_share < 1:
            raise ValueError("relay_share must be in (0, 1) (or None).")

    def choose(self, instance: Instance) -> Planner:
        """The search planner for ``instance``: ``pyvrp`` below ``large_targets`` targets and for
        range-bound missions up to ``whole_targets``, else ``decompose``."""
        from .pyvrp_planner import PyVRPPlanner

        n = instance.num_targets
        if n < self.large_targets or (n <= self.whole_targets and not payload_binds(instance)):
            return PyVRPPlanner(max_iterations=self.iterations)
        from .decompose import DecomposePlanner

        return DecomposePlanner(workers=self.workers, on_progress=self.on_progress)

    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan within ``time_limit`` seconds (wall clock, every member included), labelled ``auto``."""
        deadline = Deadline(time_limit)
        if instance.num_targets >= self.large_targets or instance.num_targets == 0:
            # Large: decompose, or PyVRP from its own start (insertion takes seconds there and
            # measured far below both: J 509 against 880-1019 at N = 1000 with light demands).
            plan = _timed_feasible(instance, self.choose(instance).solve(instance, time_limit, seed))
            return Plan(plan.routes, self.name, deadline.elapsed())
        from ..search.moves import PolishState, relocate
        from ..search.set_packing import RoutePool, pack_routes
        from .exchange import exchange
        from .insertion import CheapestInsertionPlanner
        from .pyvrp_planner import PyVRPPlanner
        from .uav_groups import PlanState

        # 5. below: the exchange phase, where the payload binds, after the searches' own deadline.
        polish = self.exchange_share is not None and payload_binds(instance)
        held = (self.exchange_share or 0.0) * time_limit if polish else 0.0
        # A relay where the payload binds and only prizes count: cold search, exchange, warm search.
        relay = polish and self.relay_share is not None and instance.alpha == 0 and instance.timing is None
        cold_share = self.relay_share if relay and self.relay_share is not None else 1.0
        searches = Deadline.ending_at(deadline.at - held)
        search = PyVRPPlanner(max_iterations=self.iterations)
        colds: tuple[PyVRPPlanner, ...] = (search,)
        top = prize_only_range_bound(instance)
        pool = RoutePool(instance) if top and self.pack_share is not None else None
        pack_s = 0.0 if pool is None else float(self.pack_share or 0.0) * time_limit
        if top:  # see the module docstring: restarts, and a strict second search
            long_routes = instance.num_targets >= self.perturb_from * instance.num_uavs
            perturbations = self.max_perturbations if long_routes else None
            search = replace(search, restart_after=self.restart_after, max_perturbations=perturbations)
            strict = () if self.strict_penalty is None else (replace(search, max_penalty=self.strict_penalty),)
            colds = (search, *strict)

        def objective(plan: Plan) -> float:
            if instance.timing is not None:
                return evaluate(instance, plan).objective  # the decayed J
            return PlanState(instance, plan).objective()

        # 1. Construction: feasible, deterministic, and the fallback if the searches do worse.
        start = CheapestInsertionPlanner().solve(instance, self.construction_share * time_limit, seed)
        plans = [_timed_feasible(instance, start)]
        # 2. Cold searches: PyVRP from its own start (each keeps its best feasible solution). On a
        # prize-only, range-bound mission each search, the continuation included, gets an equal
        # share of the time left; elsewhere the one search gets it all, unless halfway through it
        # has not beaten the construction (``floor``: it has collapsed, and stops there).
        for j, cold in enumerate(colds):
            if searches.left() > _MIN_SEARCH_S:
                if top:  # the two recombinations' time held back
                    budget, floor = (searches.left() - 2 * pack_s) / (len(colds) + 1 - j), None
                else:  # PyVRP keeps its own margin: a search not followed by another needs no more
                    budget, floor = cold_share * searches.left(), plans[0]
                solved = cold.solve(instance, budget, seed + j, floor=floor, pool=pool)
                plans.append(_timed_feasible(instance, solved))
        collapsed = objective(plans[-1]) <= objective(plans[0])  # the last search against the construction
        if relay and searches.left() > _MIN_SEARCH_S:  # the exchange on the cold search's plan, the warm start
            plans.append(Plan(exchange(instance, plans[-1].routes, searches.at - _MARGIN_SHARE * time_limit)))

        def recombine(until: float) -> None:
            # The best plan made of the routes the searches visited, if it has more prize.
            if pool is not None and until - time.perf_counter() > _MIN_SEARCH_S:
                best = max(reversed(plans), key=objective)
                if (packed := pack_routes(instance, pool, best.routes, until)) is not None:
                    plans.append(Plan(packed))

        recombine(time.perf_counter() + pack_s)
        # 3. Continuation from the best plan so far, for what is left (elsewhere only after a collapse);
        # with the recombination in ``pack_rounds`` parts, each followed by one.
        rounds = self.pack_rounds if pool is not None else 1
        for r in range(rounds):
            base = max(reversed(plans), key=objective)  # ties: the latest plan
            left = (searches.left() - _MARGIN_SHARE * time_limit - (rounds - r) * pack_s) / (rounds - r)
            if left > _MIN_SEARCH_S and (top or collapsed or relay):
                solved = search.solve(instance, left, seed + len(colds) + r, initial=base, pool=pool)
                plans.append(_timed_feasible(instance, solved))
            recombine(time.perf_counter() + pack_s if r < rounds - 1 else searches.at - _MARGIN_SHARE * time_limit)
        # 4. Choice by the exact J (ties: the latest plan).
        best = max(reversed(plans), key=objective)
        # 5. Exchange: better unserved targets in place of served ones (never lowers J, keeps the plan
        # feasible, on a timed mission in time too); PyVRP makes no such swap (it would drop a prize first).
        stop = deadline.at - _EXCHANGE_MARGIN_SHARE * time_limit
        if polish:
            best = _timed_feasible(instance, Plan(exchange(instance, best.routes, stop)))
        # 6. Relocation: served targets moved between routes while J rises (the balance term, which
        # PyVRP does not see; untimed missions), in what is left of the margin.
        if instance.timing is None:
            state = PolishState.of(instance, best.routes)
            while time.perf_counter() < stop and relocate(state):
                pass
            best = Plan(tuple(tuple(r) for r in state.routes))
        return Plan(best.routes, self.name, deadline.elapsed())


def _timed_feasible(instance: Instance, plan: Plan) -> Plan:
    """``plan`` itself on an untimed mission; on a timed one, the plan made to keep every window,
    endurance and landing time by the timing rule (:func:`models.repair.repair_routes`: a feasible
    plan is kept as it is), whatever its planner knew of time."""
    if instance.timing is None:
        return plan
    routes = repair_routes(instance, plan.routes)
    if routes == plan.routes:
        return plan
    repaired = Plan(routes, plan.planner, plan.wall_s)
    assert not violations(instance, repaired), "repair_routes returns a feasible plan"
    return repaired
