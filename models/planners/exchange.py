"""Prize exchange: put better unserved targets into routes, in place of worse ones (Eq. (1)).

On large missions the fleet's capacity binds (every UAV flies at 99 % of its
payload or more), so J is decided by *which* targets are served: a plan gains by
serving an unserved target u of a high prize per unit of demand in place of a
served target t of a lower one. PyVRP's local search, run on groups of
neighbouring routes, seldom finds such a move, because it takes two steps
(drop t, which loses prize, then insert u, which the full payload forbids), and
u may lie outside the group's cell (for example close to the depot, where every
route passes). This module makes those moves directly over the whole plan:

* **insert** u into route k where its payload and range still allow it (route k: one that passes
  near u, or any with payload and range to spare for the detour, an empty UAV's included);
* **swap** t on route k for u, u inserted at its cheapest place in the route
  without t.

Each move is taken only if J = prize - alpha * distance - beta * Psi rises,
balance term included, and the route stays within capacity and range (with
:data:`models.problem.TOLERANCE`), so the plan is feasible and never worse
after every move. For each unserved target (highest prize per demand first) the
best move over the routes that pass near it is made. The search is
deterministic: the same plan in, the same plan out.

Lengths are leg sums asked of the instance's metric (:mod:`models.metric`) for the
legs in question, as :func:`models.problem.route_length` sums them; no N x N matrix
is built. The k-d tree that finds the routes near a target uses the coordinates
(a straight line is never longer than a detour around a zone).

On a timed mission (``instance.timing``) the prize term of J is each route's decayed prize
``sum p_i f_i(t_i)``, and a move is also checked in time, by :mod:`models.timing` only and only
where its range and capacity hold: u's place in a route is chosen among its cheapest legs
(:data:`_TIMED_PLACES`) by :meth:`models.timing.RouteTimes.insertion_value` (u's decayed prize less
what the later stops lose; -inf where a window or the endurance breaks), for a swap in the route
without t (the few t of the best plain gains, :data:`_TIMED_SWAPS`); the move made is re-timed whole
(:func:`models.timing.route_times`). Untimed missions take exactly the moves they took before.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from ..problem import TOLERANCE, Instance
from ..search import detour
from ..search.timed import insertion_bounds
from ..timing import TIME_TOLERANCE, RouteTimes, route_times

__all__ = ["exchange"]

#: Route nodes near an unserved target whose routes are tried for it.
_NEAREST_NODES = 32
#: On a timed mission: u's cheapest legs of a route whose timed value is asked, ...
_TIMED_PLACES = 8
#: ... and the served targets, best plain swap gain first, tried as the one u replaces.
_TIMED_SWAPS = 4


def exchange(instance: Instance, routes: Sequence[Sequence[int]], stop_at: float) -> tuple[tuple[int, ...], ...]:
    """Routes improved by insert and swap moves until none improves J or ``perf_counter() >= stop_at``.

    Parameters
    ----------
    instance
        The mission.
    routes
        A feasible plan's routes (target indices per UAV, fleet order).
    stop_at
        Absolute ``time.perf_counter()`` deadline in seconds.

    Returns
    -------
    The improved routes: feasible, J never below that of ``routes``.
    """
    state = _Routes(instance, routes)
    while time.perf_counter() < stop_at and state.one_pass(stop_at):
        pass
    return tuple(tuple(r) for r in state.routes)


class _Routes:
    """The routes with each UAV's length and load, and J's balance sums kept up to date."""

    def __init__(self, instance: Instance, routes: Sequence[Sequence[int]]) -> None:
        self.ins = instance
        self.routes = [list(r) for r in routes]
        self.served = np.zeros(instance.num_targets, dtype=bool)
        for r in self.routes:
            self.served[r] = True
        self.length = np.array([self._legs(k, r).sum() for k, r in enumerate(self.routes)], dtype=float)
        self.load = np.array([instance.demand[r].sum() for r in self.routes], dtype=float)
        finite = np.isfinite(instance.capacity)
        #: 1 / capacity where finite, 0 where unbounded (such a UAV's use counts as 0 in Psi).
        self.inv_capacity = np.where(finite, 1.0 / np.where(finite, instance.capacity, 1.0), 0.0)
        #: On a timed mission: each route's decayed prize, and its slack while it is unchanged.
        self.value: np.ndarray | None = None
        self._times: dict[int, RouteTimes] = {}
        if instance.timing is not None:
            self.value = np.array([self._timed_value(k, r) for k, r in enumerate(self.routes)])

    # -- distances ---------------------------------------------------------------------------
    def _nodes(self, k: int, route: Sequence[int]) -> np.ndarray:
        """Node indices start base, targets, end base of UAV k."""
        return np.array([self.ins.start_node(k), *route, self.ins.end_node(k)], dtype=int)

    def _between(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Leg lengths between node arrays ``a`` and ``b`` (elementwise, same shape), from the instance's metric."""
        return self.ins.metric.pairs(a, b)

    def _legs(self, k: int, route: Sequence[int]) -> np.ndarray:
        """The route's legs; none for the empty route (it flies nothing)."""
        if not route:
            return np.zeros(0)
        nodes = self._nodes(k, route)
        return self._between(nodes[:-1], nodes[1:])

    def _insertions(self, k: int, route: Sequence[int], u: int) -> tuple[np.ndarray, ...]:
        """UAV k flying ``route``: its nodes [m + 2], their lengths to u [m + 2], its legs [m + 1] and the
        extra length of u on each leg [m + 1] (:func:`models.search.detour`; the empty route flies nothing)."""
        nodes = self._nodes(k, route)
        to_u = self._between(nodes, np.full(len(nodes), u))
        legs = self._between(nodes[:-1], nodes[1:])
        return nodes, to_u, legs, detour(to_u[:-1], to_u[1:], legs, bool(route))

    # -- the objective -----------------------------------------------------------------------
    def _balance_after(self, k: int, new_load: np.ndarray) -> np.ndarray:
        """Psi (variance of capacity use over the fleet) with UAV k's load set to each of ``new_load``."""
        use = self.load * self.inv_capacity
        s1, s2, n = use.sum() - use[k], (use**2).sum() - use[k] ** 2, len(use)
        new_use = new_load * self.inv_capacity[k]
        return (s2 + new_use**2) / n - ((s1 + new_use) / n) ** 2

    # -- the search --------------------------------------------------------------------------
    def one_pass(self, stop_at: float) -> bool:
        """One sweep over the unserved targets, best prize per demand first; True if a move was made."""
        ins = self.ins
        ratio = ins.prize / np.maximum(ins.demand, 1e-12)
        owners, coords = [], []
        for k, r in enumerate(self.routes):
            nodes = self._nodes(k, r)
            owners.append(np.full(len(nodes), k))
            coords.append(ins.points[nodes])
        owner = np.concatenate(owners)
        tree = cKDTree(np.concatenate(coords))
        slack = ins.capacity - self.load
        worst = ratio[self.served].min() if self.served.any() else np.inf
        unserved = np.flatnonzero(~self.served)
        keep = (ratio[unserved] > worst) | (ins.demand[unserved] <= slack.max() + TOLERANCE)
        unserved = unserved[keep][np.argsort(-ratio[unserved[keep]], kind="stable")]
        moved = False
        nearest = min(_NEAREST_NODES, len(owner))
        for u in unserved:
            if time.perf_counter() >= stop_at:
                break
            _, near = tree.query(ins.points[u], k=nearest)
            best_gain, best_move = TOLERANCE, None
            for k in np.union1d(owner[np.atleast_1d(near)], self._room_for(u)):
                if self.value is None:
                    gain, move = self._best_move(int(k), int(u))
                else:
                    gain, move = self._best_timed_move(int(k), int(u), best_gain)
                if gain > best_gain:
                    best_gain, best_move = gain, move
            if best_move is not None and self._apply(*best_move):
                moved = True
        return moved

    def _room_for(self, u: int) -> np.ndarray:
        """The routes that may take u by an insert: payload room for its demand, and range room for a
        lower bound on the detour through u, ``2 g - l`` (g: the straight distance from u to the route's
        nearest node, l: the route's longest leg; any leg a -> b gives d(a, u) + d(u, b) - d(a, b) >= that).

        When the range binds, the routes near u are often full while one farther off (an empty UAV at
        its base, a route with range to spare) could still fly to u; without these, u stays stranded."""
        ins = self.ins
        spare = ins.range - self.length
        room = (self.load + ins.demand[u] <= ins.capacity + TOLERANCE) & (spare > TOLERANCE)
        if not room.any():
            return np.zeros(0, dtype=int)
        candidates = np.flatnonzero(room)
        keep = []
        for k in candidates:
            nodes = self._nodes(int(k), self.routes[k])
            gap = np.linalg.norm(ins.points[nodes] - ins.points[u], axis=1).min()
            longest = self._legs(int(k), self.routes[k]).max(initial=0.0)
            if 2 * gap - longest <= spare[k] + TOLERANCE:
                keep.append(k)
        return np.array(keep, dtype=int)

    def _best_move(self, k: int, u: int) -> tuple[float, tuple | None]:
        """The best move of target u onto route k: (gain in J, (k, u, positions removed)).

        Insert (nothing removed) or swap (one target removed). Two-for-one swaps were tried
        and gained nothing on N = 3000 (capacity binds by tenths of a demand, not by whole targets).
        """
        route = self.routes[k]
        nodes, to_u, legs, insert = self._insertions(k, route, u)  # insert [m + 1]: u's extra length on each leg
        best: tuple[float, tuple | None] = (0.0, None)
        # 1. Insert u where it is cheapest.
        i = int(np.argmin(insert))
        gain = self._gains(k, u, np.zeros((1, 0), dtype=int), np.zeros(1), insert[i : i + 1])
        if gain[0] > best[0]:
            best = (float(gain[0]), (k, u, ()))
        m = len(route)
        if m == 0:
            return best
        # 2. Swap: drop the target at position j, insert u on the cheapest leg of the route without it.
        saved, added = self._swap_lengths(nodes, to_u, legs, insert)
        positions = np.arange(m)[:, None]
        gain = self._gains(k, u, positions, saved, added)
        j = int(np.argmax(gain))
        if gain[j] > best[0]:
            best = (float(gain[j]), (k, u, (j,)))
        return best

    # -- on a timed mission ---------------------------------------------------------------
    def _timed_value(self, k: int, route: Sequence[int]) -> float:
        """The decayed prize of UAV k flying ``route``, -inf where it breaks a window or the endurance."""
        line = route_times(self.ins, k, route)
        return float((self.ins.prize[list(route)] * line.fraction).sum()) if line.feasible else -np.inf

    def _route_times(self, k: int) -> RouteTimes:
        """Route k's timeline and slack (:class:`models.timing.RouteTimes`), kept while it is unchanged."""
        if k not in self._times:
            self._times[k] = RouteTimes(self.ins, k, self.routes[k])
        return self._times[k]

    def _best_timed_move(self, k: int, u: int, threshold: float) -> tuple[float, tuple | None]:
        """:meth:`_best_move` on a timed mission: (gain in J, (k, u, positions removed, u's position))
        of the best insert or swap of u onto route k whose gain exceeds ``threshold`` (else (0, None)).

        The swaps tried are those of the best plain gains, with the replaced target's prize counted
        at its decayed value; u's place is the best timed one among its cheapest legs."""
        ins, route = self.ins, self.routes[k]
        assert self.value is not None
        best: tuple[float, tuple | None] = (threshold, None)
        # 1. Insert u at its best timed place in the route.
        gain, at = self._timed_place(k, u, route, self._route_times(k), self.length[k], self.load[k], best[0])
        if gain > best[0]:
            best = (gain, (k, u, (), at))
        m = len(route)
        if m == 0:
            return best if best[1] is not None else (0.0, None)
        # 2. Swap: the plain gains of dropping each target (its decayed prize) and inserting u.
        saved, added = self._swap_lengths(*self._insertions(k, route, u))
        plain = self._gains(k, u, np.arange(m)[:, None], saved, added)  # [m]
        fraction = self._route_times(k).line.fraction  # [m]
        plain = plain + ins.prize[route] * (1.0 - fraction)  # j loses its decayed prize, not its full one
        for j in np.argsort(-plain, kind="stable")[:_TIMED_SWAPS].tolist():
            if not plain[j] > best[0]:
                break
            rest = route[:j] + route[j + 1 :]
            length = self.length[k] - saved[j] if rest else 0.0  # the empty route flies nothing
            load = self.load[k] - ins.demand[route[j]]
            gain, at = self._timed_place(k, u, rest, RouteTimes(ins, k, rest), length, load, best[0])
            if gain > best[0]:
                best = (gain, (k, u, (j,), at))
        return best if best[1] is not None else (0.0, None)

    def _timed_place(
        self, k: int, u: int, route: list[int], times: RouteTimes, length: float, load: float, threshold: float
    ) -> tuple[float, int]:
        """The best gain in J over route k as it is now (above ``threshold``, else -inf) of flying
        ``route`` (of ``length`` and ``load``, timed by ``times``) with u inserted, and u's position.

        Its cheapest legs that may keep time (:func:`models.search.timed.insertion_bounds`) are tried
        in order while their plain gain (u's prize undecayed, an upper bound) can beat the best so far."""
        ins, timing = self.ins, self.ins.timing
        assert self.value is not None and timing is not None
        if load + ins.demand[u] > ins.capacity[k] + TOLERANCE:
            return -np.inf, 0
        _, to_u, _, extra = self._insertions(k, route, u)
        depart, room, fast = insertion_bounds(ins, times)
        may = depart + to_u[:-1] / fast <= timing.latest[u] + TIME_TOLERANCE
        may &= (to_u[:-1] + to_u[1:]) / fast + timing.service[u] <= room + TIME_TOLERANCE
        extra = np.where(may, extra, np.inf)  # [m + 1]: a place that cannot keep time is never tried
        base = float((ins.prize[route] * times.line.fraction).sum()) - float(self.value[k])
        balance = self._balance_after(k, np.array([self.load[k], load + ins.demand[u]]))
        rest = base - ins.alpha * (length - self.length[k]) - ins.beta * (balance[1] - balance[0])
        best, where = threshold, -1
        for at in np.argsort(extra, kind="stable")[:_TIMED_PLACES].tolist():
            if length + extra[at] > ins.range[k] + TOLERANCE:
                break  # the cheaper legs failed already (or cannot keep time: inf)
            bound = rest + ins.prize[u] - ins.alpha * extra[at]
            if bound <= best:
                break
            gain = rest - ins.alpha * extra[at] + times.insertion_value(u, at)  # -inf: time breaks
            if gain > best:
                best, where = gain, at
        return (best, where) if where >= 0 else (-np.inf, 0)

    def _swap_lengths(
        self, nodes: np.ndarray, to_u: np.ndarray, legs: np.ndarray, insert: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """For each stop j of a non-empty route (# [m]): the length saved by dropping it, and the length
        u adds on the cheapest leg of the route without it (the new leg, or one before or after).

        ``nodes`` [m + 2] are the route's nodes with its bases, ``to_u`` [m + 2] their lengths to u,
        ``legs`` [m + 1] its legs and ``insert`` [m + 1] u's extra length on each leg."""
        m = len(nodes) - 2
        bridge = self._between(nodes[:-2], nodes[2:])  # [m] the leg that replaces j's two legs
        saved = detour(legs[:-1], legs[1:], bridge)  # [m] length saved by dropping j
        on_bridge = detour(to_u[:-2], to_u[2:], bridge)  # [m] u on the new leg
        prefix = np.minimum.accumulate(insert)  # cheapest of legs 0..i
        suffix = np.minimum.accumulate(insert[::-1])[::-1]  # cheapest of legs i..m
        left = np.r_[np.inf, prefix[: m - 1]]  # legs before j's first leg
        right = np.r_[suffix[2:], np.inf]  # legs after j's second leg
        return saved, np.minimum(on_bridge, np.minimum(left, right))

    def _gains(self, k: int, u: int, removed: np.ndarray, saved: np.ndarray, added: np.ndarray) -> np.ndarray:
        """Change of J for each candidate (-inf where infeasible): u in, positions ``removed`` [C, r] out.

        ``saved`` and ``added`` [C] are the length the removals save and u's insertion adds.
        """
        ins = self.ins
        out = np.asarray(self.routes[k], dtype=int)[removed] if removed.size else np.zeros(removed.shape, dtype=int)
        new_load = self.load[k] - ins.demand[out].sum(1) + ins.demand[u]
        new_length = self.length[k] - saved + added
        balance = self._balance_after(k, np.array([self.load[k]]))[0]
        gain = (
            ins.prize[u]
            - ins.prize[out].sum(1)
            - ins.alpha * (added - saved)
            - ins.beta * (self._balance_after(k, new_load) - balance)
        )
        ok = (new_load <= ins.capacity[k] + TOLERANCE) & (new_length <= ins.range[k] + TOLERANCE)
        return np.where(ok, gain, -np.inf)

    def _apply(self, k: int, u: int, removed: tuple[int, ...], at: int | None = None) -> bool:
        """Make the move if it holds when recomputed exactly: drop ``removed``, insert u on its cheapest
        leg (or at position ``at``: a timed move, re-timed whole).

        Returns whether the move was made (the route stays feasible and J rises), else nothing changes.
        """
        ins, old = self.ins, self.routes[k]
        route = [t for j, t in enumerate(old) if j not in removed]
        if at is None:
            at = int(np.argmin(self._insertions(k, route, u)[3]))
        route.insert(at, u)
        length, load = float(self._legs(k, route).sum()), float(ins.demand[route].sum())
        if length > ins.range[k] + TOLERANCE or load > ins.capacity[k] + TOLERANCE:
            return False
        out = [old[j] for j in removed]
        if self.value is None:
            prize = ins.prize[u] - ins.prize[out].sum()
        else:
            value = self._timed_value(k, route)  # -inf where time breaks
            prize = value - self.value[k]
        balance = self._balance_after(k, np.array([self.load[k], load]))
        gain = prize - ins.alpha * (length - self.length[k]) - ins.beta * (balance[1] - balance[0])
        if gain <= TOLERANCE:
            return False
        self.served[out] = False
        self.served[u] = True
        self.routes[k], self.length[k], self.load[k] = route, length, load
        if self.value is not None:
            self.value[k] = value
            self._times.pop(k, None)
        return True
