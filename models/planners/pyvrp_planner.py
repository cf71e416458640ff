"""The whole LSH-TOP solved jointly by PyVRP's iterated local search (the strong reference).

The mission maps onto a prize-collecting VRP with a heterogeneous fleet:

* each UAV k is a vehicle type with ``num_available=1``, its own start and end
  base (identical base coordinates share one PyVRP depot), capacity ``Q_k``
  (Eq. (6)) and ``max_distance`` = ``floor(L_k * s)`` (Eq. (7));
* each target is an optional client (``required=False``) with its demand and a prize;
* distances are ``ceil(d_ij * s)`` integers for the scale ``s``, so a route whose
  integer length fits ``floor(L_k * s)`` also fits ``L_k`` in real arithmetic.
  Demands are rounded up and capacities down for the same reason.

PyVRP minimises ``sum of arc costs + uncollected prizes``. With unit distance cost 1
and integer prizes ``round(p_i * s * w)`` this equals ``s * w`` times
``alpha * length - collected prize`` (plus a constant) for ``w = 1 / alpha``, i.e. it
maximises ``prize - alpha * distance`` of Eq. (1). The balance term ``beta * Psi`` is
*not* modelled: PyVRP has no cost on the spread of load shares, so the plan is
scored by Eq. (1) afterwards but not steered by Psi.

On a timed mission (``instance.timing`` set) PyVRP also gets the time, in its own terms
(:mod:`models.planners.pyvrp_timing`): integer durations (a minute of flight as many units as its
length, rounded so that PyVRP is never ahead of the rule of :mod:`models.timing`), one duration matrix per airspeed
(wind: asymmetric), each target's window and hover time, each UAV's ready time, latest landing and
endurance, and a decaying value as mutually exclusive tiers of copies (from ``tier_targets``
targets on, whole prizes, the order left to the exact J). The last ``polish_share`` of the time
(``decay_polish_share`` from ``tier_targets`` on) then improves the repaired plan in the exact decayed
J (:func:`models.search.relocate.improve`).
Both models' ``ProblemData`` (whole prizes, then tiers) come from one build (one length matrix, one
duration matrix per airspeed) counted inside the time limit, and the reordering of late routes
and the post-optimisation stop with the clock: through the service at N = 1000, K = 20 (20
airspeeds), budget 30 s, the planner took 28.3 s of its 29 s (44.5 s before; served 846 against
730, decayed value 1266 against 1114, no violation; ``python -m scripts.bench_service_timed
--targets 1000 --uavs 20 --budget 30``, 2-core machine under load).

Measured (2-core development machine, shared): on 12 TOPTW files with one UAV (c101, c103, c105,
c107, r101, r103, r105, r107, rc101, rc103, rc105, rc107) at 10 s, a mean gap of 0.28 % to the
optima, 10 of 12 matched, no re-timed violation (``uavplan bench --planners pyvrp,auto --toptw
c101,...,rc107 --uavs 1 --time-limit 10``; auto the same); on 3 ``sar`` missions (N = 100, K = 6,
half of the targets on the avalanche curve) at 10 s, +4.25 % decayed prize over the plan made
without the curves, both scored with them (``python -m scripts.bench_decay --sizes 100 --uavs 6
--count 3 --planner pyvrp --time-limit 10``; auto +4.44 %).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..problem import Instance, Plan, evaluate, route_length
from ..repair import repair_routes
from ..search.set_packing import RoutePool
from .base import Deadline
from .pyvrp_timing import (
    Clock,
    TimedClients,
    duration_matrices,
    timed_clients,
    vehicle_times,
)

__all__ = ["PyVRPPlanner"]

#: When alpha == 0 (Chao TOP instances) one prize unit is worth
#: ``_TIE_BREAK_WEIGHT * max range / mean prize`` distance units: distance only breaks ties
#: and steers the search. 1e3 beat 3e2 and 3e3 (and fixed weights 1e2, 1e3, 1e4) on ten
#: Chao instances at 3 s; much larger weights swamp PyVRP's capped penalty on excess distance.
_TIE_BREAK_WEIGHT = 1e3
#: Upper bound on ``s * w * sum(prizes)``, far below int64 (PyVRP sums costs in int64).
_MAX_TOTAL_PRIZE = 2.0**50
#: Largest distance PyVRP accepts in a matrix (``pyvrp.constants.MAX_VALUE``).
_MAX_DISTANCE = 2**44
#: Seconds kept back for conversion and checks, plus this share of the time limit.
_MARGIN_S, _MARGIN_SHARE = 0.02, 0.03
#: A large decaying mission's search resumes from its best plan while more than this share of the
#: time limit (and at least _RESUME_MIN_S seconds) is left.
_RESUME_SHARE, _RESUME_MIN_S = 0.1, 0.5


@dataclass(frozen=True)
class PyVRPPlanner:
    """Joint planner: one PyVRP run over all targets and UAVs.

    Parameters
    ----------
    name
        Registry name of the planner.
    max_iterations
        Stop after this many iterated-local-search iterations (deterministic for a
        seed); ``None`` means the clock alone stops the search.
    distance_scale
        Factor s turning lengths (instance units) into PyVRP integers; the rounding
        loses at most one unit 1/s per arc. Must be positive.
    polish_share
        On a timed mission, the share of the time limit kept for the exact post-optimisation
        (:func:`~models.search.relocate.improve`), in [0, 1); unused without a timing.
    decay_polish_share
        The same share for a decaying mission of ``tier_targets`` targets or more (one model of whole
        prizes, no tiers: the exact decayed J orders the routes and trades targets), in [0, 1). Measured
        with auto on five ``sar`` missions (N = 300, K = 6, 10 s, decayed prize over planning without the
        curves, one run each, load 4-6): 0.65 +4.84 % mean, +3.71 % min; 0.5 +3.91 %, +3.10 %; prizes
        times flight fractions (an order-free discount, the model this replaced) at 0.65 +2.58 %, -0.10 %
        and at 0.5 +4.24 %, +1.94 %. (``python -m scripts.bench_decay --sizes 300 --uavs 6 --count 5
        --planner auto --time-limit 10``.)
    tier_targets
        Decaying missions with fewer targets are planned with whole prizes, then value tiers; from
        this many on with one model of whole prizes (tiers multiply the clients, up to 900 at N = 300,
        and the searches starve). Must be >= 1.
    restart_after
        Iterations without a new best after which the iterated local search goes back to its best
        solution (PyVRP's ``num_iters_no_improvement``); ``None``: PyVRP's default (150,000, which a
        search of seconds never reaches). Must be >= 1.
    max_penalty
        Cap on PyVRP's penalty per unit of excess distance or load (its ``max_penalty``); ``None``:
        PyVRP's default (1e5). A higher cap keeps the search nearer the feasible region where large
        prizes would otherwise pay for a slightly too long route (Chao files). Must be positive.
    max_perturbations
        Most clients one perturbation of the iterated local search removes or inserts (PyVRP's
        ``PerturbationParams.max_perturbations``); ``None``: PyVRP's default (25). Must be >= 1.

    ``pyvrp`` in the registry keeps PyVRP's own settings: it is the reference that ``auto`` is
    measured against. ``auto`` sets ``restart_after``, ``max_penalty`` and ``max_perturbations`` for
    its small-mission searches (:mod:`models.planners.auto`).
    """

    name: str = "pyvrp"
    max_iterations: int | None = None
    distance_scale: float = 1e5
    polish_share: float = 0.1
    decay_polish_share: float = 0.65
    tier_targets: int = 200
    restart_after: int | None = None
    max_penalty: float | None = None
    max_perturbations: int | None = None

    def __post_init__(self) -> None:
        if self.max_iterations is not None and self.max_iterations < 0:
            raise ValueError("max_iterations must be >= 0 (or None).")
        if not (math.isfinite(self.distance_scale) and self.distance_scale > 0):
            raise ValueError("distance_scale must be positive and finite.")
        for field in ("polish_share", "decay_polish_share"):
            if not 0 <= getattr(self, field) < 1:
                raise ValueError(f"{field} must be in [0, 1).")
        if self.tier_targets < 1:
            raise ValueError("tier_targets must be >= 1.")
        if self.restart_after is not None and self.restart_after < 1:
            raise ValueError("restart_after must be >= 1 (or None).")
        if self.max_penalty is not None and not (math.isfinite(self.max_penalty) and self.max_penalty > 0):
            raise ValueError("max_penalty must be positive and finite (or None).")
        if self.max_perturbations is not None and self.max_perturbations < 1:
            raise ValueError("max_perturbations must be >= 1 (or None).")

    def solve(
        self,
        instance: Instance,
        time_limit: float,
        seed: int,
        initial: Plan | None = None,
        floor: Plan | None = None,
        pool: RoutePool | None = None,
    ) -> Plan:
        """A feasible plan within ``time_limit`` seconds (wall clock, set-up included).

        ``initial``, when given, is PyVRP's warm start (its ``initial_solution``) instead
        of a random solution improved by one exhaustive local search; its routes should be
        feasible, and the result is then never worse in PyVRP's integer cost.
        ``floor``, when given, is a plan the search has to beat: if halfway through the first
        search (half of its time, or of ``max_iterations``) its best solution costs no less than
        ``floor`` in PyVRP's integer cost (arc lengths plus the prizes of the targets left out; a
        search with no feasible solution yet costs more than any), the search has collapsed and
        stops there, and the plan returned is its best so far, early
        (:class:`~models.planners.auto.AutoPlanner` then goes on from ``floor``).
        ``pool``, when given on an untimed mission, receives every feasible route of every candidate
        solution the search visits (:class:`~models.search.set_packing.RoutePool`, for
        :func:`~models.search.set_packing.pack_routes`); the search itself is the same.
        Falls back to dropping targets (:func:`models.repair.repair_routes`) if PyVRP's
        best solution is infeasible in real arithmetic, which the conservative
        rounding should rule out.
        """
        deadline = Deadline(time_limit)  # the import counts too: the first one takes ~0.1 s
        import pyvrp

        if instance.num_targets == 0:
            return Plan.empty(instance, self.name, deadline.elapsed())
        end = deadline.at - _MARGIN_S - _MARGIN_SHARE * time_limit  # the searches end here
        best: list[tuple[int, ...]] | None = None
        best_j = -math.inf
        # Every model's ProblemData from one build (matrices, tiers), inside the deadline: the
        # searches share what is left.
        values = _models(instance, self.tier_targets)
        models = self._problem_data(instance, pyvrp, values)
        for j, (data, timed) in enumerate(models):
            # Each model in turn, for an equal share of the time left, warm-started from the best plan so far.
            until = time.perf_counter() + (end - time.perf_counter()) / (len(models) - j)
            warm = initial if best is None else Plan(tuple(best))
            share = self.decay_polish_share if values == ["decay"] else self.polish_share
            routes, collapsed = self._search(
                instance, pyvrp, data, timed, until, seed, warm, share, floor if j == 0 else None, pool
            )
            if collapsed or (len(models) == 1 and values != ["decay"]):
                return Plan(tuple(routes), self.name, deadline.elapsed())
            if (value := evaluate(instance, Plan(tuple(routes))).objective) > best_j:
                best, best_j = routes, value
        assert best is not None
        # On a large decaying mission the exact post-optimisation often ends (no move left) well
        # before its share of the time: the search resumes from the best plan for what is left
        # (not with max_iterations, which makes a run independent of the clock).
        restarts = 0
        resume = values == ["decay"] and self.max_iterations is None
        while resume and end - time.perf_counter() > max(_RESUME_MIN_S, _RESUME_SHARE * time_limit):
            restarts += 1
            data, timed = models[0]
            routes, _ = self._search(instance, pyvrp, data, timed, end, seed + restarts, Plan(tuple(best)), share)
            if (value := evaluate(instance, Plan(tuple(routes))).objective) > best_j:
                best, best_j = routes, value
        return Plan(tuple(best), self.name, deadline.elapsed())

    def _search(
        self,
        instance: Instance,
        pyvrp,
        data,
        timed: TimedClients | None,
        until: float,
        seed: int,
        initial: Plan | None,
        polish_share: float,
        floor: Plan | None = None,
        pool: RoutePool | None = None,
    ) -> tuple[list[tuple[int, ...]], bool]:
        """One PyVRP run on ``data`` until ``until`` (``time.perf_counter()``), its best solution as
        feasible routes; on a timed mission (``timed``: its clients' tiers) the last ``polish_share``
        of the run reorders the routes that break the rule and improves them in the exact J. With
        ``floor``, the run stops halfway if it has not beaten it by then (see :meth:`solve`); the
        flag says whether it did (and the polish is then skipped)."""
        from pyvrp.exceptions import PenaltyBoundWarning
        from pyvrp.stop import MaxIterations, MultipleCriteria

        polish = polish_share * (until - time.perf_counter()) if timed is not None else 0.0
        stop: Deadline | MultipleCriteria | _FloorCheck = Deadline.ending_at(until - polish)
        if self.max_iterations is not None:
            stop = MultipleCriteria([stop, MaxIterations(self.max_iterations)])
        if floor is not None:
            floor_cost = _cost(pyvrp, data, _warm_start(data, floor, pyvrp, instance, timed))
            halfway = time.perf_counter() + 0.5 * (until - polish - time.perf_counter())
            check_iteration = None if self.max_iterations is None else self.max_iterations // 2
            stop = _FloorCheck(stop, floor_cost, halfway, check_iteration)
        with warnings.catch_warnings():
            # PyVRP warns when its penalty on excess distance hits its bound (large prize
            # weights on Chao files); the plan is rechecked below, so the warning is noise here.
            warnings.simplefilter("ignore", category=PenaltyBoundWarning)
            start = None if initial is None else _warm_start(data, initial, pyvrp, instance, timed)
            result = pyvrp.solve(
                data,
                stop,
                seed=seed,
                collect_stats=False,
                display=False,
                params=self._params(pyvrp, pool if timed is None else None),
                initial_solution=start,
            )
        # Vehicle type k is UAV k; client i is target i (timed: a tier of target timed.target[i]).
        # Rounding is conservative, so a feasible PyVRP solution should need no repair; an
        # infeasible one gets repaired.
        routes: list[tuple[int, ...]] = [()] * instance.num_uavs
        for route in result.best.routes():
            clients = [activity.idx for activity in route if activity.is_client()]
            routes[route.vehicle_type()] = tuple(clients if timed is None else timed.target[clients].tolist())
        collapsed = isinstance(stop, _FloorCheck) and stop.collapsed is True
        if timed is None:
            return list(repair_routes(instance, routes)), collapsed
        if collapsed:
            until = time.perf_counter()  # no polish: the caller goes on from its floor
        from ..search.relocate import improve, resequence, route_value

        # Each route that breaks the rule repaired as it is and reordered first; the better of the
        # two by its decayed prize less its length cost (a target is on one route only, so any mix
        # of the two plans' routes is a plan).
        # The reordering shares the polish time with improve: it stops at the midpoint (a route it
        # does not reach is kept as it is, and then the two candidates below are the same).
        plain = repair_routes(instance, routes)
        halfway = time.perf_counter() + 0.5 * max(0.0, until - time.perf_counter())
        orders: list[tuple[int, ...]] = []
        for k, route in enumerate(routes):  # each route an equal share of the time left (a fitting one needs none)
            share = time.perf_counter() + max(0.0, halfway - time.perf_counter()) / (len(routes) - k)
            orders.append(resequence(instance, k, route, share))
        reordered = repair_routes(instance, orders)

        def score(k: int, route: tuple[int, ...]) -> float:
            return route_value(instance, k, route) - instance.alpha * route_length(instance, k, route)

        routes = [max(pair, key=lambda r: score(k, r)) for k, pair in enumerate(zip(plain, reordered, strict=True))]
        return list(improve(instance, routes, until)), collapsed

    def _params(self, pyvrp, pool: RoutePool | None = None):
        """PyVRP's ``SolveParams``: its defaults but for ``restart_after``, ``max_penalty`` and
        ``max_perturbations``, and with ``pool`` a callback that fills it."""
        from pyvrp.IteratedLocalSearch import IteratedLocalSearchParams
        from pyvrp.PenaltyManager import PenaltyParams
        from pyvrp.search import PerturbationParams

        settings: dict[str, object] = {}
        ils: dict[str, object] = {}
        if self.restart_after is not None:
            ils["num_iters_no_improvement"] = self.restart_after
        if pool is not None:
            ils["callbacks"] = _PoolCallback(pool)
        if ils:
            settings["ils"] = IteratedLocalSearchParams(**ils)  # type: ignore[arg-type]
        if self.max_penalty is not None:
            settings["penalty"] = PenaltyParams(max_penalty=self.max_penalty)
        if self.max_perturbations is not None:
            settings["perturbation"] = PerturbationParams(max_perturbations=self.max_perturbations)
        return pyvrp.SolveParams(**settings)

    # -- model building ----------------------------------------------------------
    def _problem_data(
        self, instance: Instance, pyvrp, values: Sequence[str] = ("tiers",)
    ) -> list[tuple[object, TimedClients | None]]:
        """PyVRP ``ProblemData``, one per entry of ``values``: depots first (unique bases), then one
        location per target; on a timed mission also its clients' tiers
        (:class:`~models.planners.pyvrp_timing.TimedClients`), a decaying value as tiers, whole
        prizes (``"tiers"``, ``"whole"``; ``"decay"``: whole prizes on a large decaying mission, see
        :func:`~models.planners.pyvrp_timing.timed_clients`). The matrices and vehicle types are
        built once and shared; only the clients differ."""
        s, n, k_count = self.distance_scale, instance.num_targets, instance.num_uavs
        bases, base_of = np.unique(np.concatenate([instance.start, instance.end]), axis=0, return_inverse=True)
        base_of = base_of.reshape(-1)  # [2K]: depot of each start base, then of each end base
        xy = np.concatenate([bases, instance.xy])  # [num_bases + N, 2]
        # Distances from instance.metric (straight lines, or e.g. around no-fly zones): each base is
        # the first start/end node at its place, then the targets.
        first_node = n + np.unique(base_of, return_index=True)[1]  # [num_bases]
        nodes = np.concatenate([first_node, np.arange(n)])
        lengths = instance.metric.matrix(nodes)
        dist = np.ceil(lengths * s)
        if dist.max(initial=0) > _MAX_DISTANCE:
            raise ValueError("distance_scale is too large for this instance's distances.")
        dist = dist.astype(np.int64)
        np.fill_diagonal(dist, 0)

        prize = np.rint(instance.prize * s * _prize_weight(instance, s)).astype(np.int64)

        # One load dimension unless every UAV is unbounded; an unbounded UAV gets a capacity
        # above the total demand.
        demand = np.ceil(instance.demand * s).astype(np.int64)
        if np.isfinite(instance.capacity).any():
            big = int(demand.sum()) + 1
            capacity = [[min(math.floor(q * s), big) if math.isfinite(q) else big] for q in instance.capacity]
            deliveries = [[int(q)] for q in demand]
        else:
            capacity, deliveries = [[]] * k_count, [[]] * n

        depots = [pyvrp.Depot(location=b) for b in range(len(bases))]
        timing = instance.timing
        if timing is None:
            durations, profile = [np.zeros_like(dist)], [0] * k_count
        else:
            clock = Clock.of(instance, s)
            durations, profile = duration_matrices(instance, nodes, clock, lengths)
        vehicle_types = [
            pyvrp.VehicleType(
                num_available=1,
                capacity=capacity[k],
                start_depot=int(base_of[k]),
                end_depot=int(base_of[k_count + k]),
                max_distance=math.floor(instance.range[k] * s),
                unit_distance_cost=1,
                profile=profile[k],
                **({} if timing is None else vehicle_times(instance, k, clock)),
            )
            for k in range(k_count)
        ]
        locations = [pyvrp.Location(x=float(x), y=float(y)) for x, y in xy]
        distances = [dist] * len(durations)
        built = []
        for value in values:
            timed: TimedClients | None = None
            if timing is None:
                clients = [
                    pyvrp.Client(location=len(bases) + i, delivery=deliveries[i], prize=int(prize[i]), required=False)
                    for i in range(n)
                ]
                groups: list = []
            else:
                units = s * _prize_weight(instance, s)
                timed = timed_clients(instance, pyvrp, clock, len(bases) + np.arange(n), deliveries, units, value)
                clients, groups = timed.clients, timed.groups
            data = pyvrp.ProblemData(locations, clients, depots, vehicle_types, distances, durations, groups)
            built.append((data, timed))
        return built


class _FloorCheck:
    """A PyVRP stopping criterion: ``stop``'s, and at the check (the first call at or after
    ``check_time``, or the ``check_iteration``-th call when given: one call an iteration) a verdict
    on the run: collapsed if its best cost is no less than ``floor_cost``; a collapsed run stops."""

    def __init__(self, stop, floor_cost: int, check_time: float, check_iteration: int | None) -> None:
        self.stop, self.floor_cost = stop, floor_cost
        self.check_time, self.check_iteration = check_time, check_iteration
        self.calls = 0
        self.collapsed: bool | None = None  # None until the check

    def __call__(self, best_cost: float) -> bool:
        self.calls += 1
        if self.collapsed is None:
            due = (
                self.calls >= self.check_iteration
                if self.check_iteration is not None
                else time.perf_counter() >= self.check_time
            )
            if due:
                self.collapsed = best_cost >= self.floor_cost
        return bool(self.collapsed) or self.stop(best_cost)


class _PoolCallback:
    """PyVRP iterated-local-search callbacks that hand each feasible route of every candidate to
    a :class:`~models.search.set_packing.RoutePool` (vehicle type k is UAV k, client i target i).
    Routes already seen are recognised by (vehicle type, prizes, length) before their visits are
    read, which keeps the cost per iteration low (about 5-10 % more time per iteration on p4.3.l)."""

    def __init__(self, pool: RoutePool) -> None:
        self.pool = pool
        self.seen: set[tuple[int, int, int]] = set()

    def on_start(self, ils) -> None:
        pass

    def on_end(self, result) -> None:
        self._add(result.best)

    def on_restart(self, best) -> None:
        pass

    def on_best(self, best) -> None:
        pass

    def on_iteration(self, current, candidate, best, cost_evaluator) -> None:
        self._add(candidate)

    def _add(self, solution) -> None:
        for route in solution.routes():
            if route.is_feasible():
                key = (route.vehicle_type(), route.prizes(), route.distance())
                if key not in self.seen:
                    self.seen.add(key)
                    self.pool.add(key[0], [activity.idx for activity in route if activity.is_client()], key[2])


def _cost(pyvrp, data, solution) -> int:
    """``solution``'s PyVRP cost (arc costs plus the prizes left out), feasible or not: its
    penalised cost with every penalty zero."""
    zero = pyvrp.CostEvaluator([0.0] * data.num_load_dimensions, 0.0, 0.0)
    return int(zero.penalised_cost(solution))


def _models(instance: Instance, tier_targets: int) -> list[str]:
    """The value of each PyVRP model run in turn on ``instance`` (see
    :func:`~models.planners.pyvrp_timing.timed_clients`): one model of whole prizes untimed or
    without decay; with decay below ``tier_targets`` targets, first the whole prizes, then the tiers
    warm-started from it (the whole prizes are an easier search: measured on sar missions at N = 40,
    PyVRP with tiers alone was below PyVRP planning without the curves); from ``tier_targets`` on,
    one model of whole prizes (``"decay"``: no extra client, the larger ``decay_polish_share`` of the
    time for the exact decayed J). Measured with auto on five ``sar`` missions each (K = 6, 10 s,
    decayed prize over planning without the curves): at N = 300 whole + tiers -0.62 % (ahead on 2 of
    5), whole prizes with 0.65 of the time in the exact J +4.84 % (5 of 5); at N = 100 whole + tiers
    +3.68 % (5 of 5).

    A third model whose UAVs take off by the rule's earliest first stop (PyVRP's ``start_late``:
    never more permissive than the rule's endurance, stricter when a first window opens late) was
    tried where waits may break an endurance, and dropped: on six missions of
    tests/test_timed_pyvrp.py's ``timed_mission`` (N = 100, K = 6, 5 s) its share of the time cost
    more than it found (mean J 79.43 with it, 80.03 without)."""
    if instance.timing is None or not instance.timing.decays:
        return ["whole"]
    if instance.num_targets >= tier_targets:
        return ["decay"]
    return ["whole", "tiers"]


def _warm_start(data, plan: Plan, pyvrp, instance: Instance, timed: TimedClients | None):
    """``plan`` as a PyVRP ``Solution``: UAV k's route is vehicle type k's, client i is target i;
    on a timed mission each target is the tier its start of service by the rule meets."""
    routes = []
    for k, route in enumerate(plan.routes):
        if not route:
            continue
        clients = list(route)
        if timed is not None:
            start = instance.route_times(k, route).start
            clients = [timed.client_for(i, float(t)) for i, t in zip(route, start, strict=True)]
        routes.append(pyvrp.Route(data, clients, k))
    return pyvrp.Solution(data, routes)


def _prize_weight(instance: Instance, scale: float) -> float:
    """Distance units one unit of prize is worth: 1 / alpha, or a tie-break weight when alpha == 0.

    The tie-break weight is ``_TIE_BREAK_WEIGHT * max range / mean prize`` (dimensionless),
    so PyVRP's penalty on excess distance keeps the same force whatever the units.
    The weight is capped so that all prizes together stay below ``_MAX_TOTAL_PRIZE``.
    """
    positive = instance.prize[instance.prize > 0]
    if instance.alpha > 0:
        weight = 1.0 / instance.alpha
    elif positive.size and instance.range.max() > 0:
        weight = _TIE_BREAK_WEIGHT * float(instance.range.max()) / float(positive.mean())
    else:
        weight = 1.0
    total = float(instance.prize.sum()) * scale
    return min(weight, _MAX_TOTAL_PRIZE / total) if total > 0 else weight
