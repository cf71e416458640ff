"""Relocate and insert single targets on a timed mission, scored by the exact decayed J.

PyVRP sees a decaying value only through tiers (:mod:`models.planners.pyvrp_timing`) and the
balance term not at all; a repair may also have dropped targets whose endurance PyVRP judged
otherwise. :func:`improve` takes a feasible plan of a timed mission (``instance.timing`` set) and
makes moves that raise the exact J (Eq. (1) with each prize ``p_i f_i(t_i)``,
:func:`models.problem.evaluate`), first improvement, until none is left or the clock stops it:

* **insert** an unserved target where it gains most;
* **relocate** a served target: take it out (re-timing its route by the rule) and put it back
  where it gains most, in any route, or leave it out if that is better (a far target that delays
  better ones).

Every insertion is asked of :class:`models.timing.RouteTimes` (``insertion_value``: the target's
decayed prize less what the later stops lose; -inf where a window, the endurance or the landing
time breaks), every removal re-timed by :func:`models.timing.route_times`; range and capacity are
checked against ``TOLERANCE``. Each move keeps the plan feasible, so the result is.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np

from ..problem import TOLERANCE, Instance, route_length
from ..timing import RouteClock, RouteTimes, insertion_table, route_times, travel_minutes, value_fraction
from .insertion import insertion_deltas
from .two_opt import reversal_deltas

__all__ = ["improve", "lateness", "resequence", "route_value"]

#: Least gain in J a move must bring (instance units), against float noise.
_MIN_GAIN = 1e-9
#: Routes of more stops are left to the repair (each reordering step tries O(m^2) routes).
_RESEQUENCE_MAX_STOPS = 40


def route_value(instance: Instance, k: int, route: Sequence[int]) -> float:
    """The decayed prize UAV k collects on ``route``: the sum of ``p_i f_i(start of service)``."""
    if not len(route):
        return 0.0
    line = route_times(instance, k, route)
    return float((instance.prize[list(route)] * line.fraction).sum())


def lateness(instance: Instance, k: int, route: Sequence[int]) -> float:
    """How far UAV k's ``route`` breaks the rule, minutes: each start of service after its window
    closes, the airborne time beyond the endurance and the landing after ``land_by``, summed (0: it fits)."""
    if not len(route):
        return 0.0
    timing = instance.timing
    assert timing is not None
    line = route_times(instance, k, route)
    late = np.maximum(0.0, line.start - timing.latest[list(route)]).sum()
    return float(late + max(0.0, line.airborne - line.endurance) + max(0.0, line.landing - line.land_by))


def resequence(instance: Instance, k: int, route: Sequence[int], until: float = math.inf) -> tuple[int, ...]:
    """UAV k's ``route`` reordered, before any target is dropped, until it keeps the rule if it can:
    the reversal of a stretch or the move of one stop that lowers :func:`lateness` most, repeatedly
    (range and capacity held). A route PyVRP found feasible with a later take-off than the rule's
    (:mod:`models.planners.pyvrp_timing`) often fits once reversed. A fitting route, or one of more
    than 40 stops, is returned as it is; so is the best order so far once ``time.perf_counter()``
    passes ``until``, or after as many steps as the route has stops.

    Each order is timed by the rule (:class:`models.timing.RouteClock`) on the route's leg minutes,
    taken once (:func:`models.timing.travel_minutes` between every two of its nodes)."""
    best = [int(i) for i in route]
    m = len(best)
    if not m or m > _RESEQUENCE_MAX_STOPS or time.perf_counter() >= until:
        return tuple(best)
    orders = _Orders(instance, k, best)
    order = list(range(m))  # positions on ``route``
    score = orders.lateness(order)
    steps = 0
    while score > 0 and steps < m:
        steps += 1
        found = None
        candidates = [order[:a] + order[a:b][::-1] + order[b:] for a in range(m) for b in range(a + 2, m + 1)]
        for a in range(m):
            rest = order[:a] + order[a + 1 :]
            candidates += [[*rest[:b], order[a], *rest[b:]] for b in range(m) if b != a]
        out = False
        for c, cand in enumerate(candidates):
            if c % 32 == 0 and time.perf_counter() >= until:
                out = True
                break
            value = orders.lateness(cand)
            if value < score - 1e-12 and orders.lengths(cand) <= instance.range[k] + TOLERANCE:
                score, found = value, cand
        if found is not None:
            order = found
        if found is None or out:
            break
    return tuple(best[p] for p in order)


class _Orders:
    """The orders of one route (lists of positions on it) timed by the rule of :mod:`models.timing`
    on a table of the leg minutes between the route's nodes (local ids: 0 the start base, 1..m the
    stops, m + 1 the end base), taken once; with their lengths on a table of the leg lengths."""

    def __init__(self, instance: Instance, k: int, route: Sequence[int]) -> None:
        ids = np.array([instance.start_node(k), *route, instance.end_node(k)], dtype=int)
        a, b = np.meshgrid(ids, ids, indexing="ij")
        table = travel_minutes(instance, k, a.reshape(-1), b.reshape(-1)).reshape(a.shape)
        self.legs = instance.metric.pairs(a.reshape(-1), b.reshape(-1)).reshape(a.shape)
        self.clock = dataclasses.replace(RouteClock.of(instance, k, route), minutes=lambda x, y: table[x, y])
        self.instance, self.route, self.end = instance, np.asarray(route, dtype=int), len(route) + 1

    def _nodes(self, order: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        kept = np.asarray(order, dtype=int)
        return np.r_[0, kept + 1, self.end], kept

    def lengths(self, order: Sequence[int]) -> float:
        """The length of the route flown in ``order``."""
        nodes, _ = self._nodes(order)
        return float(self.legs[nodes[:-1], nodes[1:]].sum())

    def lateness(self, order: Sequence[int]) -> float:
        """:func:`lateness` of the route flown in ``order``."""
        line = self.clock.line(*self._nodes(order))
        late = np.maximum(0.0, line.start - self.clock.latest[np.asarray(order, dtype=int)]).sum()
        return float(late + max(0.0, line.airborne - line.endurance) + max(0.0, line.landing - line.land_by))

    def value(self, order: Sequence[int]) -> float | None:
        """The decayed prize of the route flown in ``order``; None where it breaks the rule."""
        line = self.clock.line(*self._nodes(order))
        if not line.feasible:
            return None
        stops = self.route[np.asarray(order, dtype=int)]
        timing = self.instance.timing
        assert timing is not None
        fraction = value_fraction(timing, stops, line.start) if timing.decays else 1.0
        return float((self.instance.prize[stops] * fraction).sum())


@dataclasses.dataclass(frozen=True)
class _Route:
    """One UAV's route with its length, load, decayed value and :class:`RouteTimes` (one timing)."""

    stops: list[int]
    length: float
    load: float
    value: float
    times: RouteTimes

    @classmethod
    def of(cls, instance: Instance, k: int, stops: list[int]) -> _Route:
        times = RouteTimes(instance, k, stops)
        value = float((instance.prize[stops] * times.line.fraction).sum()) if stops else 0.0
        return cls(stops, route_length(instance, k, stops), float(instance.demand[stops].sum()), value, times)


class _Plan:
    """Routes with their lengths, loads, decayed values and :class:`RouteTimes`, kept per UAV."""

    def __init__(self, instance: Instance, routes: Sequence[Sequence[int]]) -> None:
        self.ins = instance
        self.kept = [_Route.of(instance, k, list(map(int, r))) for k, r in enumerate(routes)]
        self.served = np.zeros(instance.num_targets, dtype=bool)
        for r in self.routes:
            self.served[r] = True

    @property
    def routes(self) -> list[list[int]]:
        return [r.stops for r in self.kept]

    @property
    def load(self) -> np.ndarray:
        return np.array([r.load for r in self.kept])

    def psi(self, load: np.ndarray) -> float:
        """The balance term Psi (Eq. (2)) for per-UAV ``load``."""
        cap = self.ins.capacity
        return float(np.where(np.isinf(cap), 0.0, load / cap).var())

    def set_route(self, k: int, route: list[int] | _Route) -> None:
        self.kept[k] = route if isinstance(route, _Route) else _Route.of(self.ins, k, route)

    def insertion_gains(self, k: int, kept: _Route, i: int, above: float = -np.inf) -> tuple[float, int]:
        """``(gain in J, position)`` of target i's best insertion into UAV k's route ``kept`` (the
        plan's other routes as they are), among the positions whose gain could pass ``above``;
        ``(-inf, -1)`` where none fits."""
        ins = self.ins
        load = self.load
        load[k] = kept.load
        if kept.load + ins.demand[i] > ins.capacity[k] + TOLERANCE:
            return -np.inf, -1
        nodes = np.array([ins.start_node(k), *kept.stops, ins.end_node(k)])
        added = insertion_deltas(ins.metric, nodes, np.array([i]), flown=bool(kept.stops))[:, 0]  # [m + 1]
        psi = self.psi(load)
        load[k] += ins.demand[i]
        cost = ins.alpha * added + ins.beta * (self.psi(load) - psi)  # [m + 1]
        bound = ins.prize[i] - cost  # the gain if i kept its whole prize and delayed no one
        (positions,) = np.nonzero((kept.length + added <= ins.range[k] + TOLERANCE) & (bound > above))
        if not positions.size:
            return -np.inf, -1
        gain = insertion_table(kept.times, [i], positions)[0] - cost[positions]
        best = int(np.argmax(gain))
        return float(gain[best]), int(positions[best])

    def best_insertion(self, i: int) -> tuple[float, int, int]:
        """``(gain in J, uav, position)`` of target i's best insertion; gain -inf where none fits."""
        best = (-np.inf, -1, -1)
        for k, kept in enumerate(self.kept):
            gain, p = self.insertion_gains(k, kept, i, best[0])
            if gain > best[0]:
                best = (gain, k, p)
        return best

    def objective_change_of_removal(self, k: int, position: int) -> tuple[float, _Route] | None:
        """The change in J of taking stop ``position`` off route k, and the route left (None if that
        route breaks the rule: a later take-off can leave a wait airborne)."""
        ins, kept = self.ins, self.kept[k]
        rest = _Route.of(ins, k, kept.stops[:position] + kept.stops[position + 1 :])
        if rest.stops and not rest.times.line.feasible:
            return None
        load = self.load
        before = self.psi(load)
        load[k] = rest.load
        change = (
            rest.value - kept.value - ins.alpha * (rest.length - kept.length) - ins.beta * (self.psi(load) - before)
        )
        return float(change), rest


def improve(instance: Instance, routes: Sequence[Sequence[int]], until: float) -> tuple[tuple[int, ...], ...]:
    """``routes`` (feasible on the timed ``instance``) improved by insert, relocate, swap and reversal
    moves in the exact J, until no move gains or ``time.perf_counter()`` passes ``until``."""
    assert instance.timing is not None, "improve needs a timed instance"
    plan = _Plan(instance, routes)
    improved = True
    while improved and time.perf_counter() < until:
        improved = False
        for i in range(instance.num_targets):
            if time.perf_counter() >= until:
                break
            if plan.served[i]:
                improved |= _relocate(plan, i)
            else:
                improved |= _insert(plan, i) or _swap(plan, i)
        for k in range(instance.num_uavs):
            if time.perf_counter() >= until:
                break
            improved |= _reverse(plan, k, until)
    return tuple(tuple(r) for r in plan.routes)


def _insert(plan: _Plan, i: int) -> bool:
    gain, k, p = plan.best_insertion(i)
    if not gain > _MIN_GAIN:
        return False
    plan.set_route(k, [*plan.routes[k][:p], i, *plan.routes[k][p:]])
    plan.served[i] = True
    return True


def _relocate(plan: _Plan, i: int) -> bool:
    k = next(k for k, r in enumerate(plan.routes) if i in r)
    old = plan.kept[k]
    removal = plan.objective_change_of_removal(k, old.stops.index(i))
    if removal is None:
        return False
    change, rest = removal
    plan.set_route(k, rest)
    plan.served[i] = False
    gain, k2, p = plan.best_insertion(i)
    if change + max(gain, 0.0) <= _MIN_GAIN:
        plan.set_route(k, old)  # no better place: undo
        plan.served[i] = True
        return False
    if gain > 0:
        plan.set_route(k2, [*plan.routes[k2][:p], i, *plan.routes[k2][p:]])
        plan.served[i] = True
    return True


#: Served targets tried out of a route per swap: the nearest to the target coming in.
_SWAP_CANDIDATES = 6


def _swap(plan: _Plan, i: int) -> bool:
    """Unserved target i in, a served target j out of the same route, where i fits no route's payload
    as it is (the insert move's case otherwise): j among the ``_SWAP_CANDIDATES`` served targets
    nearest to i whose demand frees the payload i needs and whose value at its start of service is
    below i's prize, i put back where it gains most on the route left."""
    ins = plan.ins
    load = plan.load
    if (load + ins.demand[i] <= ins.capacity + TOLERANCE).any():
        return False
    where = {j: (k, p) for k, r in enumerate(plan.routes) for p, j in enumerate(r)}
    served = np.array(sorted(where))
    if not served.size:
        return False
    k_of = np.array([where[j][0] for j in served])
    fraction = np.array([plan.kept[k].times.line.fraction[p] for k, p in (where[j] for j in served)])
    room = ins.capacity[k_of] + TOLERANCE - load[k_of]
    ok = (ins.demand[served] >= ins.demand[i] - room) & (ins.prize[served] * fraction < ins.prize[i])
    served = served[ok]
    near = served[np.argsort(ins.metric.pairs(np.full(served.size, i), served), kind="stable")][:_SWAP_CANDIDATES]
    best: tuple[float, int, list[int] | None] = (_MIN_GAIN, -1, None)
    for j in near:
        k, position = where[int(j)]
        removal = plan.objective_change_of_removal(k, position)
        if removal is None:
            continue
        change, rest = removal
        gain, p = plan.insertion_gains(k, rest, i, best[0] - change)
        if change + gain > best[0]:
            best = (change + gain, k, [*rest.stops[:p], i, *rest.stops[p:]])
    _, k, route = best
    if route is None:
        return False
    (out,) = set(plan.routes[k]) - set(route)
    plan.set_route(k, route)
    plan.served[i], plan.served[out] = True, False
    return True


def _reverse(plan: _Plan, k: int, until: float) -> bool:
    """The reversal of the stretch of UAV k's route that raises J most (decayed prize less the length
    cost; the load is the same), if any keeps the rule and the range: a 2-opt move in the exact J."""
    ins, kept = plan.ins, plan.kept[k]
    route, m = kept.stops, len(kept.stops)
    if m < 2 or m > _RESEQUENCE_MAX_STOPS:
        return False
    orders = _Orders(ins, k, route)
    delta = reversal_deltas(orders.legs)  # [m, m]: stops a..b flown in reverse (inf where a >= b)
    best, found = kept.value - ins.alpha * kept.length + _MIN_GAIN, None
    for a, b in zip(*np.nonzero(kept.length + delta <= ins.range[k] + TOLERANCE), strict=True):
        if time.perf_counter() >= until:
            break
        order = [*range(a), *range(b, a - 1, -1), *range(b + 1, m)]
        value = orders.value(order)
        if value is not None and (score := value - ins.alpha * (kept.length + delta[a, b])) > best:
            best, found = score, order
    if found is None:
        return False
    plan.set_route(k, [route[p] for p in found])
    return True
