"""The moves of route polishing (:mod:`models.search.polish`), each scored for every UAV of a plan at once.

* **2-opt** (within a route): reverse the segment x_i..x_j; the length changes by
  ``c(a, x_j) + c(x_i, b) - c(a, x_i) - c(x_j, b)`` with a, b the nodes before x_i and after x_j.
  The best move of every route is applied together (routes are independent).
* **or-opt** (within a route): move a segment of 1-3 targets, possibly reversed, to another edge.
* **insertion**: put an unserved target at its cheapest place in a route that can still carry it
  (capacity Q_k, Eq. (6)) and fly it (range L_k, Eq. (7)); the best over all UAVs.
* **swap**: replace a served target by an unserved one in its place (a full route makes room).
* **removal**: drop a target that costs more than it brings.
* **relocate** (between routes; untimed missions, not part of :func:`models.search.polish.polish_plan`'s
  descent): move a served target to its cheapest place in another route, for the balance term
  PyVRP does not see (and any length it saves); ``auto`` ends small missions with it.

Insertion, swap and removal change a UAV's load, so they are scored by the exact change of the
whole-plan objective of Eq. (1), ``Delta J = Delta prize - alpha * Delta length - beta * Delta Psi``,
where the balance Psi (population variance of the usage rates ``U_k = load_k / Q_k``, Eq. (2))
after the move comes from the sums ``S1 = sum U`` and ``S2 = sum U^2``:
``Psi' = S2' / K - (S1' / K)^2``. The intra-route moves change no load: they change J by
``-alpha * Delta length`` alone. Every move is applied only after the route's length is
recomputed (so an asymmetric distance matrix cannot fool the deltas) and the route still fits.
Scores are numpy arrays over ``[UAV, position, ...]``; lengths come from ``instance.metric`` for the
pairs needed (no dense matrix).

On a timed mission (``instance.timing``) every move is also checked in time, by
:mod:`models.timing` only and only for candidates that pass the range and capacity tests: an
insertion by :meth:`models.timing.RouteTimes.insertion_value` (O(1) from the forward time slack;
-inf where a window or the endurance breaks), any other route by
:func:`models.timing.route_times` (``feasible``). The prize term of J is then the decayed prize
``sum p_i f_i(t_i)`` of each route (``PolishState.value``), so a move that delays a decaying target
pays for it. How the candidates are chosen and timed: :mod:`models.search.timed`. Untimed missions
take exactly the moves they took before. The routes being polished and their loads, lengths and
decayed prizes: :class:`models.search.state.PolishState` (importable from here too).
"""

from __future__ import annotations

import numpy as np

from ..problem import TOLERANCE, Instance, route_length
from ..timing import TIME_TOLERANCE
from .insertion import detour, removal_deltas
from .state import PolishState
from .timed import (
    TIMED_TRIES,
    apply_best_timed,
    best_timed_insertion,
    best_timed_swap,
    decayed_fractions,
    padded_bounds,
)
from .two_opt import reversal_deltas

__all__ = ["EPS", "PolishState", "insert", "or_opt", "relocate", "remove", "swap", "two_opt"]

#: Smallest change of the objective (or of a length) counted as an improvement.
EPS = 1e-9
#: The or-opt moves: (segment length, reversed).
_OR_OPT_MOVES = tuple((size, reverse) for size in (1, 2, 3) for reverse in (False, True))
#: Upper bound on the candidates scored at once by insertion (UAVs x edges x targets).
_INSERT_CHUNK = 1 << 21


def _distance(instance: Instance, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """c(a, b) for node index arrays of one broadcast shape, from ``instance.metric``."""
    return instance.metric.pairs(a, b)


def _balance_change(state: PolishState, change: np.ndarray) -> np.ndarray:
    """Psi' - Psi (Eq. (2)) when UAV k's usage changes by ``change[k, ...]`` (# [K, ...], one move each)."""
    usage = state.usage
    count = len(usage)
    here = usage.reshape((-1,) + (1,) * (change.ndim - 1))  # U_k, broadcast over the moves
    s1 = usage.sum() + change
    s2 = (usage**2).sum() - here**2 + (here + change) ** 2
    return np.maximum(s2 / count - (s1 / count) ** 2, 0.0) - float(usage.var())


# -- intra-route moves (load unchanged) --------------------------------------------
def two_opt(state: PolishState) -> bool:
    """Apply the best improving 2-opt move of every route; True when a route got shorter."""
    nodes, counts = state.padded()  # [K, P]
    if counts.max() < 2:
        return False
    pair = _distance(state.instance, nodes[:, :, None], nodes[:, None, :])  # [K, P, P] c(x_a, x_b)
    delta = reversal_deltas(pair)  # [K, P-2, P-2]: stops a..b reversed
    last = np.arange(nodes.shape[1] - 2)[None, None, :]  # b, within each route's own stops
    delta = np.where(last < counts[:, None, None], delta, np.inf)
    return _apply_best(state, delta, lambda r, a, b: r[:a] + r[a : b + 1][::-1] + r[b + 1 :])


def or_opt(state: PolishState) -> bool:
    """Apply the best improving segment move (1-3 targets, either direction) of every route."""
    nodes, counts = state.padded()  # [K, P]
    p = nodes.shape[1]
    if counts.max() < 2:
        return False
    pair = _distance(state.instance, nodes[:, :, None], nodes[:, None, :])  # [K, P, P]
    rows = np.arange(len(nodes))[:, None, None]
    i = np.arange(1, p - 1)[:, None]  # the segment x_i .. x_{i+size-1}
    j = np.arange(0, p - 1)[None, :]  # moved into the edge (x_j, x_{j+1})
    n = counts[:, None, None]
    deltas = []
    for size, reverse in _OR_OPT_MOVES:
        end = np.minimum(i + size, p - 1)  # the node after the segment (clipped where invalid)
        first, last = (end - 1, i) if reverse else (i, end - 1)
        cut = pair[rows, i - 1, i] + pair[rows, end - 1, end] - pair[rows, i - 1, end]
        put = pair[rows, j, first] + pair[rows, last, j + 1] - pair[rows, j, j + 1]
        valid = (i + size - 1 <= n) & (j <= n) & ((j < i - 1) | (j >= i + size))
        deltas.append(np.where(valid, put - cut, np.inf))  # [K, P-2, P-1]

    def move(route: list[int], variant: int, a: int, b: int) -> list[int]:
        # a indexes i (the segment is route[a : a + size]), b is j (insert after node x_j).
        size, reverse = _OR_OPT_MOVES[variant]
        segment, rest = route[a : a + size], route[:a] + route[a + size :]
        at = b if b <= a else b - size
        return rest[:at] + (segment[::-1] if reverse else segment) + rest[at:]

    return _apply_best(state, np.stack(deltas, 1), move)  # [K, moves, P-2, P-1]


def _apply_best(state: PolishState, delta: np.ndarray, move) -> bool:
    """For every route whose best ``delta`` (# [K, ...]) shortens it, apply ``move(route, *index)``
    (the index of the best delta), kept only when the recomputed length is shorter and the route fits."""
    if state.instance.timing is not None:
        return apply_best_timed(state, delta, move, EPS)
    flat = delta.reshape(len(delta), -1)
    best = flat.argmin(1)  # [K]
    improved = False
    for k in np.flatnonzero(flat[np.arange(len(flat)), best] < -EPS).tolist():
        index = np.unravel_index(best[k], delta.shape[1:])
        route = move(state.routes[k], *(int(x) for x in index))
        if route_length(state.instance, k, route) < state.length[k] - EPS and state.fits(k, route):
            state.set_route(int(k), route)
            improved = True
    return improved


# -- moves that change loads (scored on the whole-plan objective) ------------------
def _unserved(state: PolishState) -> np.ndarray:
    """Targets on no route and not tabu, ascending."""
    out = np.zeros(state.instance.num_targets, dtype=bool)
    for route in state.routes:
        out[route] = True
    if state.tabu.size:
        out |= state.tabu
    return np.flatnonzero(~out)


def _usage_rate(instance: Instance) -> np.ndarray:
    """1 / Q_k, 0 for an unbounded capacity: usage per unit of load; # [K]."""
    return np.where(np.isinf(instance.capacity), 0.0, 1.0 / instance.capacity)


def _best_over_unserved(state: PolishState, score) -> tuple[int, int, int] | None:
    """The (UAV, position, target) of the largest positive ``score(u)`` (# [K, A, U] gains for the
    unserved targets ``u``, -inf where infeasible), scored in chunks of the unserved targets."""
    free = _unserved(state)
    if free.size == 0:
        return None
    nodes, _ = state.padded()
    best, where = EPS, None
    for chunk in np.array_split(free, -(-free.size * nodes.size // _INSERT_CHUNK)):
        gain = score(chunk[None, None, :])  # [K, A, U]
        top = int(gain.argmax())
        if gain.flat[top] > best:
            k, a, c = np.unravel_index(top, gain.shape)
            best, where = float(gain.flat[top]), (int(k), int(a), int(chunk[c]))
    return where


def _top_over_unserved(state: PolishState, score, count: int) -> list[tuple[float, int, int, int]]:
    """The ``count`` largest positive ``score(u)`` (as :func:`_best_over_unserved`), best first:
    ``(score, UAV, position, target)``; the candidates a timed mission checks in time."""
    free = _unserved(state)
    if free.size == 0:
        return []
    nodes, _ = state.padded()
    top: list[tuple[float, int, int, int]] = []
    for chunk in np.array_split(free, -(-free.size * nodes.size // _INSERT_CHUNK)):
        gain = score(chunk[None, None, :])  # [K, A, U]
        flat = gain.reshape(-1)
        good = np.flatnonzero(flat > EPS)
        if good.size > count:
            good = good[np.argpartition(-flat[good], count - 1)[:count]]
        for index in good.tolist():
            k, a, c = np.unravel_index(index, gain.shape)
            top.append((float(flat[index]), int(k), int(a), int(chunk[c])))
    top.sort(key=lambda t: -t[0])  # stable: ties keep the order of the scores
    return top[:count]


def insert(state: PolishState) -> bool:
    """Insert the unserved target with the best objective gain at its cheapest feasible place; True if one."""
    inst = state.instance
    nodes, counts = state.padded()  # [K, P]
    p = nodes.shape[1]
    a, b = nodes[:, :-1, None], nodes[:, 1:, None]  # edges (x_e, x_{e+1}); [K, P-1, 1]
    leg, flown = _distance(inst, a, b), (counts > 0)[:, None, None]  # an empty route flies no edge
    edge = np.arange(p - 1)[None, :, None] <= counts[:, None, None]  # [K, P-1, 1], a real edge

    bounds = None if inst.timing is None else padded_bounds(state, p - 1)

    def score(u: np.ndarray) -> np.ndarray:  # u # [1, 1, U]
        to_u, from_u = _distance(inst, a, u), _distance(inst, u, b)  # [K, P-1, U]
        added = detour(to_u, from_u, leg, flown)  # [K, P-1, U]
        fits = edge & (state.length[:, None, None] + added <= inst.range[:, None, None] + TOLERANCE)
        fits &= state.load[:, None, None] + inst.demand[u] <= inst.capacity[:, None, None] + TOLERANCE
        if bounds is not None:  # a timed mission: drop the places that cannot keep time
            timing, (depart, room, fast) = inst.timing, bounds
            assert timing is not None
            fits &= depart + to_u / fast <= timing.latest[u] + TIME_TOLERANCE
            fits &= (to_u + from_u) / fast + timing.service[u] <= room + TIME_TOLERANCE
        change = _usage_rate(inst)[:, None, None] * inst.demand[u]
        gain = inst.prize[u] - inst.alpha * added
        return np.where(fits, gain - inst.beta * _balance_change(state, change), -np.inf)

    if inst.timing is None:
        best = _best_over_unserved(state, score)
    else:
        best = best_timed_insertion(state, _top_over_unserved(state, score, TIMED_TRIES), EPS)
    if best is None:
        return False
    k, e, target = best
    return _apply_if_better(state, k, [*state.routes[k][:e], target, *state.routes[k][e:]])


def swap(state: PolishState) -> bool:
    """Replace a served target by an unserved one in its place, the best gain over all UAVs; True if one."""
    inst = state.instance
    nodes, counts = state.padded()  # [K, P]
    p = nodes.shape[1]
    real = (np.arange(1, p - 1)[None, :] <= counts[:, None])[:, :, None]  # [K, P-2, 1]
    a, v, b = nodes[:, :-2, None], nodes[:, 1:-1, None], nodes[:, 2:, None]  # [K, P-2, 1]
    v = np.where(real, v, 0)  # padding read as target 0, masked below
    if not real.any():
        return False

    lost = inst.prize[v] if inst.timing is None else inst.prize[v] * decayed_fractions(state, p - 2)[:, :, None]

    def score(u: np.ndarray) -> np.ndarray:  # u # [1, 1, U]
        delta = _distance(inst, a, u) + _distance(inst, u, b) - _distance(inst, a, v) - _distance(inst, v, b)
        fits = real & (state.length[:, None, None] + delta <= inst.range[:, None, None] + TOLERANCE)
        load = state.load[:, None, None] - inst.demand[v] + inst.demand[u]  # [K, P-2, U]
        fits &= load <= inst.capacity[:, None, None] + TOLERANCE
        change = _usage_rate(inst)[:, None, None] * (inst.demand[u] - inst.demand[v])
        gain = inst.prize[u] - lost - inst.alpha * delta
        return np.where(fits, gain - inst.beta * _balance_change(state, change), -np.inf)

    if inst.timing is None:
        best = _best_over_unserved(state, score)
    else:
        best = best_timed_swap(state, _top_over_unserved(state, score, TIMED_TRIES), lost[:, :, 0], EPS)
    if best is None:
        return False
    k, position, target = best
    route = list(state.routes[k])
    route[position] = target
    return _apply_if_better(state, k, route)


def remove(state: PolishState) -> bool:
    """Drop the served target whose removal raises the objective most; True if one was dropped."""
    inst = state.instance
    nodes, counts = state.padded()  # [K, P]
    if counts.max() == 0:
        return False
    p = nodes.shape[1]
    real = np.arange(1, p - 1)[None, :] <= counts[:, None]  # [K, P-2], a target at position i
    target = np.where(real, nodes[:, 1:-1], 0)  # padding read as target 0, masked below
    saved = removal_deltas(inst.metric, nodes)  # [K, P-2]
    new_length = np.where(counts[:, None] == 1, 0.0, state.length[:, None] - saved)  # a lone target: 0
    change = -_usage_rate(inst)[:, None] * inst.demand[target]
    lost = inst.prize[target] if inst.timing is None else inst.prize[target] * decayed_fractions(state, p - 2)
    gain = -lost + inst.alpha * (state.length[:, None] - new_length)  # timed: the stops after start no later
    gain -= inst.beta * _balance_change(state, change)
    gain = np.where(real, gain, -np.inf)  # [K, P-2]
    top = int(gain.argmax())
    if gain.flat[top] <= EPS:
        return False
    k, position = np.unravel_index(top, gain.shape)
    route = state.routes[k][:position] + state.routes[k][position + 1 :]
    return _apply_if_better(state, int(k), route)


def relocate(state: PolishState) -> bool:
    """Move the served target whose move to its cheapest place in another route raises J most
    (range and capacity kept); True if one was moved. Untimed missions only (False on a timed one).

    The prize is unchanged, so the gain is ``-alpha * (added - saved) - beta * Delta Psi`` with two
    usage rates changed at once (the target's load leaves UAV a and joins UAV b). Scored for every
    served target, UAV and edge at once: # [K, P-1, M] for the M served targets, in chunks."""
    inst = state.instance
    if inst.timing is not None or inst.num_uavs < 2:
        return False
    nodes, counts = state.padded()  # [K, P]
    if counts.max() == 0:
        return False
    p = nodes.shape[1]
    real = np.arange(1, p - 1)[None, :] <= counts[:, None]  # [K, P-2], a target at position i
    owner, position = np.nonzero(real)  # the served targets' UAVs and positions, # [M]
    target = nodes[owner, position + 1]
    saved = removal_deltas(inst.metric, nodes)[owner, position]  # [M]
    left = np.where(counts[owner] == 1, 0.0, state.length[owner] - saved)  # UAV a's length without it
    a, b = nodes[:, :-1, None], nodes[:, 1:, None]  # edges (x_e, x_{e+1}); [K, P-1, 1]
    leg, flown = _distance(inst, a, b), (counts > 0)[:, None, None]
    edge = np.arange(p - 1)[None, :, None] <= counts[:, None, None]  # [K, P-1, 1], a real edge
    rate = _usage_rate(inst)
    usage = state.usage
    count = len(usage)
    s1, s2 = usage.sum(), (usage**2).sum()
    best, where = EPS, None
    for chunk in np.array_split(np.arange(target.size), -(-target.size * nodes.size // _INSERT_CHUNK)):
        t, origin = target[chunk][None, None, :], owner[chunk][None, None, :]  # [1, 1, C]
        added = detour(_distance(inst, a, t), _distance(inst, t, b), leg, flown)  # [K, P-1, C]
        fits = edge & (np.arange(count)[:, None, None] != origin)
        fits &= state.length[:, None, None] + added <= inst.range[:, None, None] + TOLERANCE
        fits &= state.load[:, None, None] + inst.demand[t] <= inst.capacity[:, None, None] + TOLERANCE
        here, there = usage[origin], usage[:, None, None]  # U_a [1, 1, C], U_b [K, 1, 1]
        d_from, d_to = -rate[origin] * inst.demand[t], rate[:, None, None] * inst.demand[t]
        s1_new = s1 + d_from + d_to
        s2_new = s2 - here**2 + (here + d_from) ** 2 - there**2 + (there + d_to) ** 2
        balance = np.maximum(s2_new / count - (s1_new / count) ** 2, 0.0) - float(usage.var())
        length_change = added + (left[chunk] - state.length[owner[chunk]])[None, None, :]
        gain = np.where(fits, -inst.alpha * length_change - inst.beta * balance, -np.inf)
        top = int(gain.argmax())
        if gain.flat[top] > best:
            to, e, c = np.unravel_index(top, gain.shape)
            best, where = float(gain.flat[top]), (int(to), int(e), int(chunk[c]))
    if where is None:
        return False
    dest, at, m = where
    source, i = int(owner[m]), int(position[m])
    before, old_from, old_to = state.objective(), state.routes[source], state.routes[dest]
    state.set_route(source, old_from[:i] + old_from[i + 1 :])
    state.set_route(dest, [*old_to[:at], old_from[i], *old_to[at:]])
    # Both routes rechecked: with a matrix that breaks the triangle inequality, a removal can lengthen.
    fits = state.fits(source, state.routes[source]) and state.fits(dest, state.routes[dest])
    if fits and state.objective() > before + EPS:
        return True
    state.set_route(source, old_from)
    state.set_route(dest, old_to)
    return False


def _apply_if_better(state: PolishState, k: int, route: list[int]) -> bool:
    """Set UAV k's route to ``route`` when it fits and raises the objective (recomputed exactly)."""
    if not state.fits(k, route):
        return False
    before = state.objective()
    old = state.routes[k]
    state.set_route(k, route)
    if state.objective() > before + EPS:
        return True
    state.set_route(k, old)
    return False
