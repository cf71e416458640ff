"""A proven upper bound on the prize of a prize-only mission (``uavplan bench bound``): column generation.

The reference values of a benchmark table can be wrong: a published score can come from an infeasible
solution or a typing error. For a small prize-only instance (a Chao TOP file: alpha = beta = 0) the
question "can any plan collect more than X?" has a provable answer, and this module computes one:

* **Routes as columns.** A plan is at most ``m_c`` routes of each UAV class c (UAVs of the same start,
  end, range and capacity), each target on at most one route. The linear relaxation of that set
  packing (HiGHS, :func:`scipy.optimize.linprog`) over the routes found so far gives duals: pi_i >= 0
  per target, mu_c >= 0 per class.
* **Pricing**: for each class, the route of the largest reduced prize ``sum_i (p_i - pi_i)`` (an
  orienteering problem for one UAV) by CP-SAT (OR-Tools) on the exact model: one ``AddCircuit`` over
  the start, the end and the targets the UAV can reach, a self-loop where it skips a target, each
  leg's length rounded *down* to 1 / :data:`SCALE`, the range rounded down, the payload where the
  capacity is finite. Every route of the mission is a route of this rounded model.
* **The bound** (Lagrangian, valid for any duals): no plan collects more than
  ``sum_i pi_i + sum_c m_c * max(0, R_c)``, where R_c is the bound CP-SAT proves on class c's
  largest reduced prize (profits rounded up to 1 / :data:`SCALE`). Routes with a positive reduced
  prize join the columns and the loop goes on; when none is left the bound is the relaxation's optimum.

With integer prizes the bound is rounded down to a multiple of their greatest common divisor (every
plan's prize is one). The best plan over the columns (the set packing solved
whole, HiGHS :func:`scipy.optimize.milp`, routes checked against unrounded lengths) is reported as a
lower value; where it meets the bound the optimum is proved. Straight-line legs (no airspace),
untimed missions only.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..metric import EuclideanMetric
from ..problem import Instance
from ..search.set_packing import uav_classes

__all__ = ["SCALE", "PrizeBound", "prize_upper_bound"]

#: Legs, ranges and reduced prizes in units of 1 / SCALE (legs and ranges rounded down, prizes up).
SCALE = 10_000
#: Slack on the reachability tests, in instance units (a leg on the limit is kept).
_EPS = 1e-9
#: A route joins the columns when its reduced prize exceeds this.
_IMPROVES = 1e-6


@dataclass(frozen=True)
class PrizeBound:
    """What the column generation proved about one instance within the time limit."""

    instance: str
    bound: float  # no plan of the mission collects more prize
    best: float  # the best plan found over the generated routes (feasible against unrounded lengths)
    converged: bool  # no route with a positive reduced prize was left: the bound is the relaxation's optimum
    rounds: int  # pricing rounds
    routes: int  # columns generated
    wall_s: float

    @property
    def proved_optimal(self) -> bool:
        return self.best >= self.bound - 1e-9

    @property
    def status(self) -> str:
        if self.proved_optimal:
            return "OPTIMAL"
        return "LP BOUND" if self.converged else "BOUND (time limit)"

    def line(self) -> str:
        kind = "optimum" if self.proved_optimal else "upper bound"
        return (
            f"{self.instance}: {kind} {self.bound:g} (best plan found {self.best:g}; {self.status}, "
            f"{self.rounds} rounds, {self.routes} routes, {self.wall_s:.1f} s)"
        )


@dataclass(frozen=True)
class _Class:
    """UAVs that are interchangeable: one start, end, range and capacity."""

    uav: int  # one of them
    count: int
    reach: tuple[int, ...]  # targets it can serve alone (out and back within the range, prize > 0)


def prize_upper_bound(
    instance: Instance, time_limit: float, workers: int = 2, routes: Sequence[Sequence[int]] = ()
) -> PrizeBound:
    """The best upper bound on the prize of ``instance`` proved within ``time_limit`` seconds.

    ``routes`` (a plan's, one per UAV in fleet order, e.g. a planner's) join the first columns, so that
    the best plan reported is at least that plan; the bound does not depend on them.

    Raises ``ValueError`` for a mission whose objective is not the prize alone (``alpha`` or ``beta``
    not 0), a timed mission, one with an airspace (the legs would not be straight lines) or one with
    prizes that are not integers.
    """
    if instance.alpha != 0 or instance.beta != 0:
        raise ValueError("bound: only prize-only missions (alpha = beta = 0) have this exact model.")
    if instance.timing is not None or not isinstance(instance.metric, EuclideanMetric):
        raise ValueError("bound: only untimed missions with straight legs (no airspace) have this model.")
    if not np.all(instance.prize == np.round(instance.prize)):
        raise ValueError("bound: the model needs integer prizes (Chao files have them).")
    started = time.perf_counter()
    stop_at = started + time_limit
    classes = _classes(instance)
    # Columns: (class index, targets); singletons first (each feasible on its own), then the plan's routes.
    columns: list[tuple[int, tuple[int, ...]]] = [(c, (i,)) for c, cls in enumerate(classes) for i in cls.reach]
    index = uav_classes(instance)
    columns += [(int(index[k]), tuple(r)) for k, r in enumerate(routes) if len(r) > 1]
    best_bound, rounds, converged = float(instance.prize[instance.prize > 0].sum()), 0, False
    while time.perf_counter() < stop_at:
        pi, mu = _duals(instance, classes, columns)
        rounds += 1
        # A target left out of the pricing for a reduced prize <= _IMPROVES could add that much.
        bound, added, priced = float(pi.sum()) + _IMPROVES * instance.num_targets * instance.num_uavs, 0, True
        for c, cls in enumerate(classes):
            left = stop_at - time.perf_counter()
            if left <= 0:
                bound = math.inf
                break
            value, proved, route = _price(instance, cls, pi, left, workers)
            bound += cls.count * max(0.0, proved)
            priced &= proved - mu[c] <= _IMPROVES
            if route and value - mu[c] > _IMPROVES:
                columns.append((c, route))
                added += 1
        best_bound = min(best_bound, bound)
        if added == 0:
            converged = priced and math.isfinite(bound)
            break
    # Every plan's prize is a multiple of the prizes' greatest common divisor (5 in Chao's sets 1 to 3).
    step = int(np.gcd.reduce(instance.prize[instance.prize > 0].astype(np.int64))) if instance.prize.any() else 1
    bound = math.floor((best_bound + 1e-6) / step) * step
    best = _best_plan(instance, classes, columns, max(1.0, stop_at - time.perf_counter()))
    return PrizeBound(
        instance=instance.name or "instance",
        bound=float(bound),
        best=best,
        converged=converged,
        rounds=rounds,
        routes=len(columns),
        wall_s=time.perf_counter() - started,
    )


def _classes(instance: Instance) -> list[_Class]:
    """The UAV classes (:func:`models.search.set_packing.uav_classes`), in class index order."""
    index = uav_classes(instance)
    out = []
    for c in range(int(index.max()) + 1 if index.size else 0):
        members = np.flatnonzero(index == c)
        k = int(members[0])
        to_start = np.hypot(*(instance.xy - instance.start[k]).T)
        to_end = np.hypot(*(instance.xy - instance.end[k]).T)
        fits = (to_start + to_end <= instance.range[k] + _EPS) & (instance.prize > 0)
        fits &= instance.demand <= instance.capacity[k]
        out.append(_Class(k, len(members), tuple(np.flatnonzero(fits).tolist())))
    return out


def _duals(instance: Instance, classes: list[_Class], columns) -> tuple[np.ndarray, np.ndarray]:
    """The set packing relaxation's duals: pi [N] per target, mu [C] per class (both >= 0)."""
    from scipy.optimize import linprog

    n = instance.num_targets
    matrix, prize, limits = _packing(instance, classes, columns)
    lp = linprog(-prize, A_ub=matrix, b_ub=limits, bounds=(0, None), method="highs")
    if lp.status != 0:
        raise RuntimeError(f"bound: the set packing relaxation failed ({lp.message})")
    duals = np.maximum(-lp.ineqlin.marginals, 0.0)
    return duals[:n], duals[n:]


def _packing(instance: Instance, classes: list[_Class], columns):
    """The set packing over ``columns``: its matrix [N + C, R] (a row per target, then per class), each
    column's prize [R] and the rows' limits [N + C] (1 per target, the class's UAV count)."""
    from scipy.sparse import lil_matrix

    n = instance.num_targets
    matrix = lil_matrix((n + len(classes), len(columns)))
    for j, (c, route) in enumerate(columns):
        for i in route:
            matrix[i, j] = 1.0
        matrix[n + c, j] = 1.0
    prize = np.array([instance.prize[list(route)].sum() for _, route in columns])
    return matrix.tocsr(), prize, np.r_[np.ones(n), [cls.count for cls in classes]]


def _price(instance: Instance, cls: _Class, pi: np.ndarray, time_limit: float, workers: int):
    """Class ``cls``'s route of the largest reduced prize: (its reduced prize, the proved bound on any
    route's, its targets in flying order); the bound is in instance units, profits rounded up."""
    from ortools.sat.python import cp_model

    k = cls.uav
    profit = instance.prize - pi
    reach = [i for i in cls.reach if profit[i] > _IMPROVES]
    if not reach:
        return 0.0, 0.0, ()
    model = cp_model.CpModel()
    xy, start, end = instance.xy, instance.start[k], instance.end[k]
    limit = float(instance.range[k])
    to_start = np.hypot(*(xy - start).T)
    to_end = np.hypot(*(xy - end).T)
    s, e = instance.num_targets, instance.num_targets + 1  # circuit node numbers of the start and the end
    arcs: list[tuple[int, int, Any]] = [(e, s, True)]  # the circuit closes through e -> s
    length: list[Any] = []
    visit: dict[int, Any] = {}
    nxt: dict[tuple[int, int], Any] = {}  # the arcs out of the start and between targets
    direct = model.new_bool_var("empty")
    arcs.append((s, e, direct))
    length.append(_units(float(np.hypot(*(end - start)))) * direct)
    for i in reach:
        visit[i] = model.new_bool_var(f"v{i}")
        arcs.append((i, i, ~visit[i]))
        first, last = model.new_bool_var(""), model.new_bool_var("")
        arcs += [(s, i, first), (i, e, last)]
        nxt[s, i] = first
        length += [_units(to_start[i]) * first, _units(to_end[i]) * last]
    for i in reach:
        legs = np.hypot(*(xy[reach] - xy[i]).T)
        for j, leg in zip(reach, legs, strict=True):
            if i != j and to_start[i] + leg + to_end[j] <= limit + _EPS:
                x = model.new_bool_var("")
                arcs.append((i, j, x))
                nxt[i, j] = x
                length.append(_units(float(leg)) * x)
    model.add_circuit(arcs)
    model.add(sum(length) <= _units(limit))
    if math.isfinite(instance.capacity[k]) and np.any(instance.demand[reach] > 0):
        grams = 1_000_000  # demands rounded down as well
        model.add(
            sum(math.floor(instance.demand[i] * grams) * v for i, v in visit.items())
            <= math.floor(instance.capacity[k] * grams)
        )
    model.maximize(sum(math.ceil(profit[i] * SCALE) * v for i, v in visit.items()))
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(min(time_limit, 120.0))
    solver.parameters.num_workers = int(workers)
    status = solver.solve(model)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return 0.0, float(sum(profit[i] for i in reach)), ()
    successor = {i: j for (i, j), x in nxt.items() if solver.value(x)}  # the arcs flown, but the last
    route, node = [], s
    while node in successor:
        node = successor[node]
        route.append(node)
    value = float(sum(profit[i] for i in route))
    return value, solver.best_objective_bound / SCALE, tuple(route)


def _units(d: float) -> int:
    return math.floor(d * SCALE)


def _best_plan(instance: Instance, classes: list[_Class], columns, time_limit: float) -> float:
    """The best prize of a plan over the columns whose routes keep the range with unrounded lengths."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    kept = [(c, r) for c, r in columns if _length(instance, classes[c].uav, r) <= instance.range[classes[c].uav] + _EPS]
    if not kept:
        return 0.0
    matrix, prize, limits = _packing(instance, classes, kept)
    result = milp(
        -prize,
        constraints=LinearConstraint(matrix, -np.inf, limits),
        integrality=np.ones(len(kept)),
        bounds=Bounds(0, 1),
        options={"time_limit": time_limit},
    )
    return float(-result.fun) if result.x is not None else 0.0


def _length(instance: Instance, k: int, route: tuple[int, ...]) -> float:
    stops = np.vstack([instance.start[k], instance.xy[list(route)], instance.end[k]])
    return float(np.hypot(*np.diff(stops, axis=0).T).sum())
