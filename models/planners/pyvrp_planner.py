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
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..problem import Instance, Plan
from ..repair import repair_routes
from .base import Deadline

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


class _Until:
    """PyVRP stopping criterion: true once ``time.perf_counter()`` passes ``at``.

    Unlike ``pyvrp.stop.MaxRuntime``, whose clock starts at its first call (after
    PyVRP's initial local search), this one counts the set-up time too.
    """

    def __init__(self, at: float) -> None:
        self.at = at

    def __call__(self, best_cost: int) -> bool:
        return time.perf_counter() >= self.at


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
    """

    name: str = "pyvrp"
    max_iterations: int | None = None
    distance_scale: float = 1e5

    def __post_init__(self) -> None:
        if self.max_iterations is not None and self.max_iterations < 0:
            raise ValueError("max_iterations must be >= 0 (or None).")
        if not (math.isfinite(self.distance_scale) and self.distance_scale > 0):
            raise ValueError("distance_scale must be positive and finite.")

    def solve(self, instance: Instance, time_limit: float, seed: int, initial: Plan | None = None) -> Plan:
        """A feasible plan within ``time_limit`` seconds (wall clock, set-up included).

        ``initial``, when given, is PyVRP's warm start (its ``initial_solution``) instead
        of a random solution improved by one exhaustive local search; its routes should be
        feasible, and the result is then never worse in PyVRP's integer cost.
        Falls back to dropping targets (:func:`models.repair.repair_routes`) if PyVRP's
        best solution is infeasible in real arithmetic, which the conservative
        rounding should rule out.
        """
        deadline = Deadline(time_limit)  # the import counts too: the first one takes ~0.1 s
        import pyvrp
        from pyvrp.exceptions import PenaltyBoundWarning
        from pyvrp.stop import MaxIterations, MultipleCriteria

        if instance.num_targets == 0:
            return Plan.empty(instance, self.name, deadline.elapsed())
        data = self._problem_data(instance, pyvrp)
        stop: _Until | MultipleCriteria = _Until(deadline.at - _MARGIN_S - _MARGIN_SHARE * time_limit)
        if self.max_iterations is not None:
            stop = MultipleCriteria([stop, MaxIterations(self.max_iterations)])
        with warnings.catch_warnings():
            # PyVRP warns when its penalty on excess distance hits its bound (large prize
            # weights on Chao files); the plan is rechecked below, so the warning is noise here.
            warnings.simplefilter("ignore", category=PenaltyBoundWarning)
            start = None if initial is None else _warm_start(data, initial, pyvrp)
            result = pyvrp.solve(data, stop, seed=seed, collect_stats=False, display=False, initial_solution=start)
        # Vehicle type k is UAV k; client i is target i. Rounding is conservative, so a
        # feasible PyVRP solution should need no repair; an infeasible one gets repaired.
        routes: list[tuple[int, ...]] = [()] * instance.num_uavs
        for route in result.best.routes():
            routes[route.vehicle_type()] = tuple(activity.idx for activity in route if activity.is_client())
        return Plan(repair_routes(instance, routes), self.name, deadline.elapsed())

    # -- model building ----------------------------------------------------------
    def _problem_data(self, instance: Instance, pyvrp):
        """PyVRP ``ProblemData``: depots first (unique bases), then one location per target."""
        s, n, k_count = self.distance_scale, instance.num_targets, instance.num_uavs
        bases, base_of = np.unique(np.concatenate([instance.start, instance.end]), axis=0, return_inverse=True)
        base_of = base_of.reshape(-1)  # [2K]: depot of each start base, then of each end base
        xy = np.concatenate([bases, instance.xy])  # [num_bases + N, 2]
        # Distances from instance.metric (straight lines, or e.g. around no-fly zones): each base is
        # the first start/end node at its place, then the targets.
        first_node = n + np.unique(base_of, return_index=True)[1]  # [num_bases]
        nodes = np.concatenate([first_node, np.arange(n)])
        dist = np.ceil(instance.metric.matrix(nodes) * s)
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
        clients = [
            pyvrp.Client(location=len(bases) + i, delivery=deliveries[i], prize=int(prize[i]), required=False)
            for i in range(n)
        ]
        vehicle_types = [
            pyvrp.VehicleType(
                num_available=1,
                capacity=capacity[k],
                start_depot=int(base_of[k]),
                end_depot=int(base_of[k_count + k]),
                max_distance=math.floor(instance.range[k] * s),
                unit_distance_cost=1,
            )
            for k in range(k_count)
        ]
        locations = [pyvrp.Location(x=float(x), y=float(y)) for x, y in xy]
        return pyvrp.ProblemData(locations, clients, depots, vehicle_types, [dist], [np.zeros_like(dist)])


def _warm_start(data, plan: Plan, pyvrp):
    """``plan`` as a PyVRP ``Solution``: UAV k's route is vehicle type k's, client i is target i."""
    routes = [pyvrp.Route(data, list(route), k) for k, route in enumerate(plan.routes) if route]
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
