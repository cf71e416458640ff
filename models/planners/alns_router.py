"""An ALNS router: one UAV's prize-collecting route by adaptive large neighbourhood search.

The sub-problem (the Router half of a hierarchical planner, Section 5.2) is a
single-vehicle orienteering problem with capacity: choose and order a subset S of
the candidate targets to maximise

    sum_{i in S} p_i - alpha * L(route),   subject to  sum_{i in S} q_i <= Q_k,  L(route) <= L_k,

where L is the length start base -> targets -> end base (0 for an empty route).
Search: a greedy ratio construction, then the ``alns`` package (Ropke & Pisinger
2006) with three destroy operators (random, worst, string removal), two repair
operators (greedy and noisy ratio insertion, each followed by 2-opt), roulette-wheel
operator selection and record-to-record travel acceptance.

On a timed mission (``instance.timing``, :mod:`models.timing`) the objective counts each prize at
its value when service starts, ``p_i f_i(t_i)``; an insertion is made only where it keeps every
window, the endurance and the landing time, and its gain is its decayed value
(:func:`models.timing.insertion_table`); a 2-opt move only where the reversed
route still fits (:func:`models.timing.route_fits`); and a destroyed route that no longer fits (a
removed first stop can move the take-off earlier, lengthening the airborne time) is cut back by the
one repair (:func:`models.repair.repair_route`) before it is refilled.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from alns import ALNS
from alns.accept import RecordToRecordTravel
from alns.select import RouletteWheel

from ..problem import Instance, route_length
from ..repair import repair_route
from ..search import insertion_deltas, removal_deltas, reversal_deltas
from ..timing import RouteTimes, insertion_table, route_fits, route_times
from .base import Deadline

__all__ = ["ALNSRouter"]

#: Length weight used when alpha == 0 (prize-only TOP), so ties go to shorter routes.
_TIE_BREAK = 1e-6


@dataclass(frozen=True)
class _Context:
    """The sub-problem in local numbering: candidates 0..m-1, start base m, end base m+1."""

    dist: np.ndarray  # [m + 2, m + 2]
    prize: np.ndarray  # [m]
    demand: np.ndarray  # [m]
    capacity: float
    limit: float  # range minus a float margin, used for insertion checks
    weight: float  # cost per unit length in the objective
    instance: Instance | None = None  # on a timed mission: the instance, for its timing
    uav: int = 0
    ids: np.ndarray | None = None  # [m]: the candidates' target indices in ``instance``

    @property
    def timed(self) -> bool:
        return self.instance is not None

    def insertion_values(self, route, candidates: np.ndarray) -> np.ndarray:
        """The decayed prize each of ``candidates`` adds at each position of ``route`` (local indices;
        # [U, P], -inf where it breaks the timing), :func:`~models.timing.insertion_table`."""
        assert self.instance is not None and self.ids is not None
        times = RouteTimes(self.instance, self.uav, self.ids[np.asarray(route, dtype=int)])
        return insertion_table(times, self.ids[candidates])

    def decayed_prize(self, route) -> float | None:
        """The route's prize at its start-of-service times, None if it breaks a window, the
        endurance or the landing time (a timed mission)."""
        assert self.instance is not None and self.ids is not None
        line = route_times(self.instance, self.uav, self.ids[np.asarray(route, dtype=int)])
        return float((self.prize[list(route)] * line.fraction).sum()) if line.feasible else None

    @property
    def start(self) -> int:
        return len(self.prize)

    @property
    def end(self) -> int:
        return len(self.prize) + 1


class _State:
    """A route (local indices, visiting order) with its length, load and objective (to minimise)."""

    __slots__ = ("ctx", "length", "load", "route", "value")

    def __init__(self, ctx: _Context, route: tuple[int, ...]) -> None:
        self.ctx, self.route = ctx, route
        idx = np.asarray(route, dtype=int)
        nodes = np.concatenate([[ctx.start], idx, [ctx.end]])
        self.length = float(ctx.dist[nodes[:-1], nodes[1:]].sum()) if route else 0.0
        self.load = float(ctx.demand[idx].sum())
        prize = float(ctx.prize[idx].sum())
        if ctx.timed:  # the decayed prize; a route that does not fit is never accepted
            decayed = ctx.decayed_prize(route)
            prize = -np.inf if decayed is None else decayed
        self.value = -(prize - ctx.weight * self.length)

    def objective(self) -> float:
        """Negated sub-problem objective: -(prize - weight * length)."""
        return self.value


class _Budget:
    """Stop criterion: the first of ``max_iterations`` iterations and the wall-clock deadline."""

    def __init__(self, max_iterations: int, deadline: Deadline) -> None:
        self.max_iterations, self.deadline, self.iterations = max_iterations, deadline, 0

    def __call__(self, rng: np.random.Generator, best: _State, current: _State) -> bool:
        if self.iterations >= self.max_iterations or self.deadline.left() <= 0:
            return True
        self.iterations += 1
        return False


def _insert(ctx: _Context, route: list[int], rng: np.random.Generator | None, noise: float) -> list[int]:
    """Greedy ratio insertion: repeatedly add the candidate with the best prize / detour ratio.

    Each step scores every (unrouted candidate, route edge) pair at once: the detour of
    target u between a and b is d(a, u) + d(u, b) - d(a, b) (d(a, b) counts 0 on the
    empty route, which has length 0; :func:`models.search.insertion_deltas`). Insertions must
    keep load <= Q and length <= L and gain prize - weight * detour > 0. With ``rng`` the ratios
    are scaled by U(1 - noise, 1 + noise).
    On a timed mission only the insertions that keep the route's timing count, and the prize is the
    decayed value the insertion adds (:func:`~models.timing.insertion_table`).
    """
    dist, in_route = ctx.dist, np.zeros(len(ctx.prize), dtype=bool)
    in_route[route] = True
    load = float(ctx.demand[route].sum())
    while True:
        nodes = np.array([ctx.start, *route, ctx.end])
        length = float(dist[nodes[:-1], nodes[1:]].sum()) if route else 0.0
        cand = np.flatnonzero(~in_route & (load + ctx.demand <= ctx.capacity))
        if cand.size == 0:
            return route
        detour = insertion_deltas(dist, nodes, cand, flown=bool(route)).T  # [U, P]
        detour[length + detour > ctx.limit] = np.inf
        prize = ctx.prize[cand]
        if ctx.timed:
            value = ctx.insertion_values(route, cand)  # [U, P]
            detour[~np.isfinite(value)] = np.inf
        pos = detour.argmin(axis=1)
        best = detour[np.arange(cand.size), pos]
        if ctx.timed:
            prize = np.where(np.isfinite(best), value[np.arange(cand.size), pos], 0.0)
        ok = np.isfinite(best) & (prize - ctx.weight * best > 0)
        if not ok.any():
            return route
        ratio = prize / (np.maximum(best, 0.0) + 1e-9)
        if rng is not None:
            ratio = ratio * rng.uniform(1.0 - noise, 1.0 + noise, size=ratio.size)
        ratio[~ok] = -np.inf
        j = int(ratio.argmax())
        route.insert(int(pos[j]), int(cand[j]))
        in_route[cand[j]] = True
        load += float(ctx.demand[cand[j]])


def _shorten(ctx: _Context, route: list[int]) -> tuple[list[int], bool]:
    """Reverse the most shortening stretch (the one 2-opt delta, :func:`models.search.reversal_deltas`) until
    none shortens, the bases fixed; returns the route and whether it got shorter."""
    improved = False
    while len(route) >= 2:
        nodes = np.array([ctx.start, *route, ctx.end])
        delta = reversal_deltas(ctx.dist[nodes[:, None], nodes[None, :]])  # [m, m]: stops a..b reversed
        move = _timed_reversal(ctx, route, delta) if ctx.timed else np.unravel_index(int(delta.argmin()), delta.shape)
        if move is None or delta[move] >= -1e-12:
            break
        a, b = move
        route[a : b + 1] = route[a : b + 1][::-1]
        improved = True
    return route, improved


#: On a timed mission, the shortening reversals 2-opt tries (shortest first) before it stops.
_TIMED_REVERSALS = 8


def _timed_reversal(ctx: _Context, route: list[int], delta: np.ndarray) -> tuple[int, int] | None:
    """The most shortening reversal ``(i, j)`` (stops i..j) of ``route`` among the first :data:`_TIMED_REVERSALS`
    that keeps its timing and its decayed prize less the length cost no worse; None: none does."""
    decayed = ctx.decayed_prize(route)
    if decayed is None:
        return None
    for flat in np.argsort(delta, axis=None, kind="stable")[:_TIMED_REVERSALS]:
        i, j = np.unravel_index(int(flat), delta.shape)
        if delta[i, j] >= -1e-12:
            return None
        reversed_ = route[:i] + route[i : j + 1][::-1] + route[j + 1 :]
        after = ctx.decayed_prize(reversed_)
        if after is not None and after - ctx.weight * float(delta[i, j]) >= decayed:
            return int(i), int(j)
    return None


def _repair(state: _State, rng: np.random.Generator | None, noise: float) -> _State:
    """Insert greedily, shorten with 2-opt, and insert again into the freed range (on a timed
    mission a route that no longer fits its timing is first cut back by the one repair)."""
    route = list(state.route)
    if state.ctx.timed and route and state.ctx.decayed_prize(route) is None:
        route = _timed_repair(state.ctx, route)
    route = _insert(state.ctx, route, rng, noise)
    route, shorter = _shorten(state.ctx, route)
    if shorter:
        route = _insert(state.ctx, route, rng, noise)
    return _State(state.ctx, tuple(route))


def _timed_repair(ctx: _Context, route: list[int]) -> list[int]:
    """``route`` (local indices) cut back by :func:`models.repair.repair_route` until it fits."""
    assert ctx.instance is not None and ctx.ids is not None
    local = {int(t): i for i, t in enumerate(ctx.ids)}
    return [local[t] for t in repair_route(ctx.instance, ctx.uav, ctx.ids[route].tolist())]


@dataclass(frozen=True)
class ALNSRouter:
    """Route one UAV over its candidate targets by ALNS (the ``alns`` package).

    Parameters
    ----------
    name
        Label of the router in plans and tables.
    max_iterations
        ALNS iteration cap; with it binding (not the clock) the route depends only on the seed.
    destroy_fraction
        Largest share of the route's visits one destroy step removes, in (0, 1].
    noise
        Relative noise U(1 - noise, 1 + noise) on insertion ratios of the noisy repair, in [0, 1].
    start_threshold
        Record-to-record travel: a candidate is accepted when at most this many mean candidate
        prizes worse than the best; falls linearly to 0 over ``max_iterations``.
    """

    name: str = "alns"
    max_iterations: int = 2000
    destroy_fraction: float = 1.0
    noise: float = 0.8
    start_threshold: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.max_iterations, numbers.Integral) and self.max_iterations > 0):
            raise ValueError("max_iterations must be positive.")
        if not 0 < self.destroy_fraction <= 1:
            raise ValueError("destroy_fraction must be in (0, 1].")
        if not 0 <= self.noise <= 1:
            raise ValueError("noise must be in [0, 1].")
        if not self.start_threshold >= 0:
            raise ValueError("start_threshold must be >= 0.")

    def route(self, instance: Instance, uav: int, targets: np.ndarray, time_limit: float, seed: int) -> tuple[int, ...]:
        """A feasible route of UAV ``uav`` over a subset of ``targets`` within ``time_limit`` seconds.

        Returns global target indices in visiting order; ``()`` when no candidate fits.
        """
        deadline = Deadline(time_limit)
        ctx, ids = _context(instance, uav, np.asarray(targets, dtype=int).reshape(-1))
        if ids.size == 0:
            return ()
        initial = _repair(_State(ctx, ()), None, 0.0)
        best = self._search(ctx, initial, deadline, np.random.default_rng(seed)) if initial.route else initial
        for state in (best, initial):
            route = tuple(int(ids[i]) for i in state.route)
            load = float(instance.demand[list(route)].sum())
            fits = load <= instance.capacity[uav] and route_length(instance, uav, route) <= instance.range[uav]
            if fits and (instance.timing is None or route_fits(instance, uav, route)):
                return route
        return ()

    def _search(self, ctx: _Context, initial: _State, deadline: Deadline, rng: np.random.Generator) -> _State:
        """Run ALNS from ``initial`` until the iteration cap or the deadline."""
        alns = ALNS(rng)
        for destroy in (self._random_removal, self._worst_removal, self._string_removal):
            alns.add_destroy_operator(destroy)
        alns.add_repair_operator(lambda state, rng: _repair(state, None, 0.0), name="greedy")
        alns.add_repair_operator(lambda state, rng: _repair(state, rng, self.noise), name="noisy")
        select = RouletteWheel([25.0, 5.0, 1.0, 0.0], decay=0.8, num_destroy=3, num_repair=2)
        threshold = self.start_threshold * float(ctx.prize.mean())
        accept = RecordToRecordTravel(threshold, 0.0, threshold / self.max_iterations, method="linear")
        result = alns.iterate(initial, select, accept, _Budget(self.max_iterations, deadline))
        return result.best_state

    def _count(self, state: _State, rng: np.random.Generator) -> int:
        """How many visits one destroy step removes: uniform in 1..ceil(fraction * |route|)."""
        return int(rng.integers(1, max(1, math.ceil(self.destroy_fraction * len(state.route))) + 1))

    def _random_removal(self, state: _State, rng: np.random.Generator) -> _State:
        """Remove a uniformly random set of visits."""
        if not state.route:
            return state
        drop = set(rng.choice(len(state.route), size=self._count(state, rng), replace=False).tolist())
        return _State(state.ctx, tuple(t for k, t in enumerate(state.route) if k not in drop))

    def _worst_removal(self, state: _State, rng: np.random.Generator) -> _State:
        """Remove the visits with the lowest prize per detour saved (ratios noised by U(0.8, 1.2))."""
        if not state.route:
            return state
        ctx, route = state.ctx, np.asarray(state.route)
        nodes = np.array([ctx.start, *state.route, ctx.end])
        saved = removal_deltas(ctx.dist, nodes)
        if len(route) == 1:
            saved = np.array([state.length])
        ratio = ctx.prize[route] / (np.maximum(saved, 0.0) + 1e-9) * rng.uniform(0.8, 1.2, size=len(route))
        drop = set(np.argsort(ratio, kind="stable")[: self._count(state, rng)].tolist())
        return _State(ctx, tuple(t for k, t in enumerate(state.route) if k not in drop))

    def _string_removal(self, state: _State, rng: np.random.Generator) -> _State:
        """Remove a string of consecutive visits starting at a random position."""
        if not state.route:
            return state
        count = self._count(state, rng)
        first = int(rng.integers(0, len(state.route) - count + 1))
        return _State(state.ctx, state.route[:first] + state.route[first + count :])


def _context(instance: Instance, uav: int, targets: np.ndarray) -> tuple[_Context, np.ndarray]:
    """The local sub-problem of UAV ``uav`` and the global ids of its usable candidates.

    Duplicates are merged, and candidates that cannot be served alone (demand above the
    capacity, or start -> target -> end longer than the range, or on a timed mission outside its
    window, the endurance or the landing time) are dropped.
    """
    s, e = instance.start_node(uav), instance.end_node(uav)
    ids = np.unique(targets)
    capacity, range_ = float(instance.capacity[uav]), float(instance.range[uav])
    limit = range_ - 1e-12 * max(1.0, range_)
    alone = instance.metric.pairs(s, ids) + instance.metric.pairs(ids, e) if ids.size else np.zeros(0)
    ids = ids[(instance.demand[ids] <= capacity) & (alone <= limit)]
    if instance.timing is not None and ids.size:
        ids = ids[np.isfinite(insertion_table(RouteTimes(instance, uav, []), ids)[:, 0])]
    nodes = np.concatenate([ids, [s, e]])
    alpha = instance.alpha
    ctx = _Context(
        dist=instance.metric.matrix(nodes),
        prize=instance.prize[ids],
        demand=instance.demand[ids],
        capacity=capacity,
        limit=limit,
        weight=alpha if alpha > 0 else _TIE_BREAK,
        **({} if instance.timing is None else {"instance": instance, "uav": uav, "ids": ids}),
    )
    return ctx, ids
