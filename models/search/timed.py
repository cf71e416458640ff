"""Time in the local search: how the moves of :mod:`models.search.moves` (and the exchange phase,
:mod:`models.planners.exchange`) meet a timed mission (issue 28, item 2).

The plain moves score range, capacity and length; on a mission with ``instance.timing`` each
candidate that passes them is then checked in time by :mod:`models.timing` alone (no second copy of
the timing rule lives here), and the prize term of J is the decayed prize ``sum p_i f_i(t_i)``:

* **2-opt and or-opt** (:func:`apply_best_timed`): per route the shortening candidates best first,
  the first that shortens it when recomputed, keeps its windows and endurance
  (:func:`models.timing.route_times`) and loses no decayed prize net of ``alpha`` times the length
  saved;
* **insertion** (:func:`best_timed_insertion`): the plain score ``p_u - alpha dL - beta dPsi`` bounds
  the timed gain from above (``f <= 1``, and the stops after u start no earlier), so the candidates
  are timed best first (:meth:`models.timing.RouteTimes.insertion_value`) until the bound falls
  below the best timed gain; places that cannot keep time are dropped from the plain scores first
  by the necessary conditions of :func:`insertion_bounds`;
* **swap** (:func:`best_timed_swap`): the best plain scores, with the replaced target counted at its
  decayed prize (:func:`decayed_fractions`), each new route re-timed whole.

At most :data:`TIMED_TRIES` candidates are timed per move (per route for 2-opt and or-opt).
"""

from __future__ import annotations

import numpy as np

from ..problem import TOLERANCE, Instance, route_length
from ..timing import RouteTimes
from .state import PolishState

__all__ = [
    "TIMED_TRIES",
    "apply_best_timed",
    "best_timed_insertion",
    "best_timed_swap",
    "decayed_fractions",
    "insertion_bounds",
    "padded_bounds",
]

#: The candidates of a move checked in time, best plain score first (per route for 2-opt and
#: or-opt, over the plan for insertion and swap).
TIMED_TRIES = 64

Candidates = list[tuple[float, int, int, int]]  # (plain score, UAV, position, target), best first


def insertion_bounds(instance: Instance, times: RouteTimes) -> tuple[np.ndarray, np.ndarray, float]:
    """Cheap necessary conditions for a target u to fit at each position e (0..m) of a timed route,
    read off its :class:`models.timing.RouteTimes` (which alone decides): ``(depart, room, fast)``.

    No leg of length d takes less than ``d / fast`` minutes, ``fast`` the UAV's airspeed plus the wind
    speed (the top ground speed). So u flown between stop e - 1 and stop e fits only if
    ``depart[e] + d(prev, u) / fast <= latest_u`` (service cannot start earlier; ``depart[0]`` is
    the ready time) and ``(d(prev, u) + d(u, next)) / fast + service_u <= room[e]``, ``room[e]`` the
    minutes of the leg it replaces plus the route's forward slack there (the next stop is delayed
    by at least the difference). Position 0 moves the take-off, so its room is ``inf``.
    """
    timing = instance.timing
    assert timing is not None
    line, k = times.line, times.uav
    depart = np.concatenate(([timing.ready[k]], line.departure))  # [m + 1]
    arrive = np.concatenate((line.arrival, [line.landing]))  # [m + 1]: at the stop after each position
    room = times.slack + arrive - depart  # [m + 1]: slack + the leg's minutes (position 0: see below)
    room[0] = np.inf
    return depart, room, float(timing.speed[k] + np.hypot(*timing.wind))


def padded_bounds(state: PolishState, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`insertion_bounds` of every route, padded (with bounds that pass) to ``width`` places;
    # [K, width, 1] twice and the top ground speeds # [K, 1, 1]."""
    k_count = len(state.routes)
    depart, room, fast = np.zeros((k_count, width)), np.full((k_count, width), np.inf), np.ones(k_count)
    for k in range(k_count):
        d, r, fast[k] = insertion_bounds(state.instance, state.times(k))
        depart[k, : len(d)], room[k, : len(r)] = d, r
    return depart[:, :, None], room[:, :, None], fast[:, None, None]


def decayed_fractions(state: PolishState, width: int) -> np.ndarray:
    """The share of its prize each stop of each route collects now (``f_i(t_i)``), padded with 1;
    # [K, width]."""
    out = np.ones((len(state.routes), width))
    for k, route in enumerate(state.routes):
        if route:
            out[k, : len(route)] = state.times(k).line.fraction
    return out


def apply_best_timed(state: PolishState, delta: np.ndarray, move, eps: float) -> bool:
    """The intra-route moves on a timed mission: per route, the candidates of ``delta`` (# [K, ...],
    the length change of ``move(route, *index)``) shorter by more than ``eps``, best first (at most
    :data:`TIMED_TRIES`); the first that shortens the route when recomputed, fits its range, windows
    and endurance and loses no decayed prize net of ``alpha`` times the length it saves is made."""
    inst = state.instance
    assert state.value is not None
    flat = delta.reshape(len(delta), -1)
    improved = False
    for k in np.flatnonzero(flat.min(1) < -eps).tolist():
        shorter = np.flatnonzero(flat[k] < -eps)
        order = shorter[np.argsort(flat[k, shorter], kind="stable")][:TIMED_TRIES]
        for flat_index in order.tolist():
            index = np.unravel_index(flat_index, delta.shape[1:])
            route = move(state.routes[k], *(int(x) for x in index))
            length = route_length(inst, k, route)
            if not (length < state.length[k] - eps and length <= inst.range[k] + TOLERANCE):
                continue
            value = state.timed_value(k, route)  # -inf: a window or the endurance broken
            if value - state.value[k] + inst.alpha * (state.length[k] - length) >= 0.0:
                state.set_route(int(k), route)
                improved = True
                break
    return improved


def best_timed_insertion(state: PolishState, candidates: Candidates, floor: float) -> tuple[int, int, int] | None:
    """The (UAV, position, target) of the best timed insertion above ``floor`` among the plain
    ``candidates``: its gain is the score with ``p_u`` replaced by
    :meth:`models.timing.RouteTimes.insertion_value` (``p_u f_u`` less what the later stops lose; -inf
    where time breaks). The score bounds it from above, so the candidates are tried best first until
    one scores below the best timed gain."""
    prize = state.instance.prize
    best, where = floor, None
    for bound, k, e, u in candidates:
        if bound <= best:
            break
        gain = bound - float(prize[u]) + state.times(k).insertion_value(u, e)
        if gain > best:
            best, where = gain, (k, e, u)
    return where


def best_timed_swap(
    state: PolishState, candidates: Candidates, lost: np.ndarray, floor: float
) -> tuple[int, int, int] | None:
    """The (UAV, position, target) of the best timed swap above ``floor`` among the plain
    ``candidates`` (scored with ``p_u`` for u and the decayed prize ``lost`` # [K, P-2] for the
    target it replaces): each new route timed by :meth:`PolishState.timed_value`, the exact change
    of its decayed prize in place of the score's."""
    prize = state.instance.prize
    assert state.value is not None
    best, where = floor, None
    for bound, k, position, u in candidates:
        route = list(state.routes[k])
        route[position] = u
        value = state.timed_value(k, route)  # -inf where time breaks
        gain = bound - (float(prize[u]) - float(lost[k, position])) + (value - float(state.value[k]))
        if gain > best:
            best, where = gain, (k, position, u)
    return where
