"""Recombination of routes: the best plan made of routes some search has already found (issue 26).

A PyVRP search visits thousands of solutions, and many of their routes are feasible on their own
(within the range and payload of their UAV) although their solution is not the best. A
:class:`RoutePool` keeps every such route seen (:mod:`models.planners.pyvrp_planner` fills it from
the iterated local search's candidates), and :func:`pack_routes` picks at most one route per UAV, no
target on two, for the most prize: a set-packing problem, solved over the pool, that may join routes
of different searches and trajectories. On a prize-only mission (alpha = 0, the team orienteering
problem of the Chao files) the prize is the whole objective, so the packing is exact there: what it
returns is the best plan of the pool.

How the packing is solved within a few hundred milliseconds on pools of 10,000-20,000 routes:

1. the linear relaxation (HiGHS, :func:`scipy.optimize.linprog`) gives each route its reduced
   prize, the prize less the dual prices of its targets and its UAV's fleet row; a route whose
   reduced prize is below ``-(bound - incumbent)`` cannot be in a plan better than the incumbent, so
   it is left out (reduced-cost fixing), and the bound itself may prove that the pool holds nothing
   better (then no integer search at all);
2. the integer problem (CP-SAT, one worker, hinted with the incumbent) on the routes of highest
   reduced prize first, 200, then twice as many at a time, with the best plan so far as the hint,
   until the clock runs out or the problem on every route left is solved to optimality.

Measured on eight pools of ``auto``'s three searches at 9.5 s on Chao files it had missed
(p4.2.f, p4.3.l, p4.3.n, p4.4.n, p7.2.s ...: 1,500-17,000 distinct routes), 1 s for the packing:
p4.2.f 678 -> 685, p4.3.l 972 -> 979 (the best known value, in 0.44 s); on three the bound proved
the incumbent best over its pool at once. Figures in docs/benchmarks.md.

UAVs with the same start, end, range and capacity are one class: a route found for one of them
fits any of them, so the class's routes are shared and its row counts its UAVs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence

import numpy as np

from ..problem import Instance, route_length

__all__ = ["RoutePool", "pack_routes", "uav_classes"]

#: Routes of the highest reduced prize in the first integer problem; each later one has twice as many.
_FIRST_COLUMNS = 200
#: Reduced prizes count as non-negative from this tolerance down (LP round-off).
_EPS = 1e-6


def uav_classes(instance: Instance) -> np.ndarray:
    """Each UAV's class index, [K]: UAVs with the same start, end, range and capacity share one."""
    keys = np.column_stack([instance.start, instance.end, instance.range, instance.capacity])
    _, index = np.unique(keys, axis=0, return_inverse=True)
    return index.reshape(-1).astype(np.int64)


class RoutePool:
    """Distinct feasible routes, each with the class of the UAV that flew it (:func:`uav_classes`).

    ``add`` is called from a search's inner loop, so it only keys and stores; ``max_routes`` bounds
    memory and the packing's work: past it, the half of lowest prize is dropped."""

    def __init__(self, instance: Instance, max_routes: int = 30_000) -> None:
        if max_routes < 1:
            raise ValueError("max_routes must be >= 1.")
        self._classes = uav_classes(instance)
        self._prize = np.asarray(instance.prize, dtype=float)
        self.max_routes = max_routes
        # (class, target set) -> (cost of the order kept, UAV that flew it, the order)
        self._routes: dict[tuple[int, frozenset[int]], tuple[float, int, tuple[int, ...]]] = {}

    def __len__(self) -> int:
        return len(self._routes)

    def add(self, k: int, route: Sequence[int], cost: float = 0.0) -> None:
        """Keep ``route`` (target indices in flight order, feasible for UAV ``k``) unless its class
        already has a route over the same targets at no more ``cost`` (its length, in any unit
        that the caller keeps the same)."""
        if not route:
            return
        key = (int(self._classes[k]), frozenset(route))
        kept = self._routes.get(key)
        if kept is None or cost < kept[0]:
            self._routes[key] = (cost, k, tuple(route))
            if kept is None and len(self._routes) > self.max_routes:
                self._shrink()

    def add_plan(self, routes: Iterable[Sequence[int]]) -> None:
        """Keep each route of a feasible plan (route k is UAV k's)."""
        for k, route in enumerate(routes):
            self.add(k, route, math.inf)  # a route already kept keeps its order

    def columns(self) -> list[tuple[int, frozenset[int], tuple[int, ...]]]:
        """Every route as (class, target set, flight order)."""
        return [(c, s, r) for (c, s), (_, _, r) in self._routes.items()]

    def flown_by(self) -> list[int]:
        """The UAV that flew each route of :meth:`columns`, in the same order."""
        return [k for _, k, _ in self._routes.values()]

    def _shrink(self) -> None:
        ranked = sorted(self._routes.items(), key=lambda kv: -float(self._prize[list(kv[0][1])].sum()))
        self._routes = dict(ranked[: self.max_routes // 2])


def pack_routes(
    instance: Instance, pool: RoutePool, incumbent: Sequence[Sequence[int]], until: float
) -> tuple[tuple[int, ...], ...] | None:
    """The plan of most prize made of the pool's routes (and ``incumbent``'s), if it has more prize
    than ``incumbent``; ``None`` if the search found none better by ``until`` (``time.perf_counter()``).

    At most one route per UAV, no target on two routes; a route is flown by a UAV of its class. The
    routes are as the pool holds them, so the plan is feasible when they were."""
    from scipy.optimize import linprog
    from scipy.sparse import csr_matrix, vstack

    pool.add_plan(incumbent)
    columns = pool.columns()
    classes = uav_classes(instance)
    num_classes = int(classes.max(initial=-1)) + 1
    n, m = instance.num_targets, len(columns)
    if m == 0 or n == 0:
        return None
    value = _values(instance, columns, pool.flown_by())
    rows = np.fromiter((i for _, s, _ in columns for i in s), dtype=np.int64)
    cols = np.repeat(np.arange(m), [len(s) for _, s, _ in columns])
    targets = csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, m))
    fleet = csr_matrix((np.ones(m), ([c for c, _, _ in columns], np.arange(m))), shape=(num_classes, m))
    matrix = vstack([targets, fleet]).tocsr()
    bounds = np.concatenate([np.ones(n), np.bincount(classes, minlength=num_classes)])
    flown = [(k, tuple(r)) for k, r in enumerate(incumbent) if r]
    best = float(_values(instance, [(0, frozenset(r), r) for _, r in flown], [k for k, _ in flown]).sum())
    chosen = {(int(classes[k]), frozenset(r)) for k, r in enumerate(incumbent) if r}

    # 1. Linear relaxation: the bound, and each route's reduced prize (HiGHS' dual prices).
    left = until - time.perf_counter()
    if left <= 0:
        return None
    lp = linprog(-value, A_ub=matrix, b_ub=bounds, bounds=(0, 1), method="highs", options={"time_limit": left})
    if lp.status == 0:
        if -lp.fun <= best + _EPS:
            return None  # the pool holds no plan with more prize
        reduced = value - matrix.T @ (-lp.ineqlin.marginals)
        order = np.argsort(-reduced, kind="stable")
        order = order[reduced[order] >= -(-lp.fun - best) - _EPS]
    else:  # out of time or numerical trouble: the routes of most prize first
        order = np.argsort(-value, kind="stable")

    # 2. Integer problems on growing sets of the most promising routes, the incumbent always in.
    if until - time.perf_counter() <= 0:
        return None  # the relaxation took the time (the index below costs ~10 us a route)
    index = {(c, s): j for j, (c, s, _) in enumerate(columns)}
    found: tuple[tuple[int, ...], ...] | None = None
    size = _FIRST_COLUMNS
    while (left := until - time.perf_counter()) > 0:
        keep = sorted(set(order[:size].tolist()) | {index[key] for key in chosen if key in index})
        solution, optimal = _solve_packing(columns, value, keep, chosen, bounds[n:], left)
        if solution is not None and (gain := float(value[solution].sum())) > best + _EPS:
            best, chosen = gain, {(columns[j][0], columns[j][1]) for j in solution}
            found = _assign(classes, [columns[j] for j in solution])
        if size >= len(order) and optimal:
            break
        size *= 2
    return found


def _solve_packing(columns, value, keep, hint, per_class, limit) -> tuple[list[int] | None, bool]:
    """CP-SAT on the routes ``keep`` (indices into ``columns``): the routes chosen (None if it found
    no solution in ``limit`` seconds) and whether they are optimal over ``keep``."""
    from ortools.sat.python import cp_model

    model = cp_model.CpModel()
    x = {j: model.new_bool_var(f"r{j}") for j in keep}
    by_target: dict[int, list] = {}
    by_class: dict[int, list] = {}
    for j in keep:
        cls, targets, _ = columns[j]
        by_class.setdefault(cls, []).append(x[j])
        for i in targets:
            by_target.setdefault(i, []).append(x[j])
    for group in by_target.values():
        if len(group) > 1:
            model.add_at_most_one(group)
    for cls, group in by_class.items():
        model.add(sum(group) <= int(per_class[cls]))
    scale = _integer_scale(value[keep])
    model.maximize(sum(round(float(value[j]) * scale) * x[j] for j in keep))
    for j in keep:
        model.add_hint(x[j], (columns[j][0], columns[j][1]) in hint)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(limit, 1e-3)
    solver.parameters.num_workers = 1
    # The LP relaxation in every node: it solved p4.3.l's 2,128 routes (979) in 2 s, level 1 not in 3 s.
    solver.parameters.linearization_level = 2
    status = solver.solve(model)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return None, False
    return [j for j in keep if solver.value(x[j])], status == cp_model.OPTIMAL


def _values(instance: Instance, columns, flown_by) -> np.ndarray:
    """Each route's share of J: its prize less alpha times its length (flown by its UAV); the
    balance term of Eq. (1) is left out (it is not a sum over routes)."""
    prize = np.asarray(instance.prize, dtype=float)
    value = np.array([prize[list(s)].sum() for _, s, _ in columns], dtype=float)
    if instance.alpha > 0:
        value -= instance.alpha * np.array(
            [route_length(instance, k, route) for (_, _, route), k in zip(columns, flown_by, strict=True)]
        )
    return value


def _integer_scale(values: np.ndarray) -> float:
    """A factor that makes the prizes integers for CP-SAT: 1 when they are, else 1e6 / max (six
    significant digits; the result is rescored in real prizes)."""
    if np.all(np.abs(values - np.rint(values)) < 1e-9):
        return 1.0
    top = float(np.abs(values).max(initial=0.0))
    return 1e6 / top if top > 0 else 1.0


def _assign(classes: np.ndarray, routes) -> tuple[tuple[int, ...], ...]:
    """The chosen routes as a plan: each to a UAV of its class, in UAV order."""
    free: dict[int, list[int]] = {}
    for k, cls in enumerate(classes.tolist()):
        free.setdefault(cls, []).append(k)
    plan: list[tuple[int, ...]] = [()] * len(classes)
    for cls, _, route in routes:
        plan[free[cls].pop(0)] = route
    return tuple(plan)
