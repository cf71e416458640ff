"""The state of route polishing (:mod:`models.search.polish`): the routes being improved, with each UAV's
load, length and, on a timed mission, decayed prize, kept up to date as the moves of
:mod:`models.search.moves` change them.

It lives apart from the moves so that the imports run one way: :mod:`models.search.moves` imports
its time checks, :mod:`models.search.timed`, and both import this module, which imports neither.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..problem import TOLERANCE, Instance, route_length
from ..timing import RouteTimes, route_times

__all__ = ["PolishState"]


@dataclass
class PolishState:
    """The routes being polished, with each UAV's load and length (kept up to date).

    ``tabu`` marks targets that insertion and swap leave out for now (a perturbation's
    removed targets, so that the search looks elsewhere first). On a timed mission ``value`` holds
    each route's decayed prize ``sum p_i f_i(t_i)`` (:func:`models.timing.route_times`).
    """

    instance: Instance
    routes: list[list[int]]
    load: np.ndarray  # [K]
    length: np.ndarray  # [K]
    tabu: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # [N] bool, or empty: none
    value: np.ndarray | None = None  # [K] decayed prize per route; None: an untimed mission
    _times: dict[int, RouteTimes] = field(default_factory=dict, repr=False)  # route k's slack, while unchanged

    @classmethod
    def of(cls, instance: Instance, routes) -> PolishState:
        """The state of ``routes`` (one target list per UAV)."""
        k_count = instance.num_uavs
        state = cls(instance, [list(r) for r in routes], np.zeros(k_count), np.zeros(k_count))
        if instance.timing is not None:
            state.value = np.zeros(k_count)
        for k, route in enumerate(state.routes):
            state.set_route(k, route)
        return state

    def copy(self) -> PolishState:
        """An independent copy (routes, loads, lengths, decayed prizes; no tabu)."""
        value = None if self.value is None else self.value.copy()
        routes = [list(r) for r in self.routes]
        return PolishState(self.instance, routes, self.load.copy(), self.length.copy(), value=value)

    @property
    def usage(self) -> np.ndarray:
        """U_k = load_k / Q_k, 0 for an unbounded capacity; # [K]."""
        inst = self.instance
        return np.where(np.isinf(inst.capacity), 0.0, self.load / inst.capacity)

    def objective(self) -> float:
        """J of Eq. (1) of the routes (each target at most once; decayed prizes on a timed mission)."""
        inst = self.instance
        if self.value is not None:
            prize = float(self.value.sum())
        else:
            prize = sum(float(inst.prize[r].sum()) for r in self.routes)
        return prize - inst.alpha * float(self.length.sum()) - inst.beta * float(self.usage.var())

    def padded(self) -> tuple[np.ndarray, np.ndarray]:
        """Node indices start, targets, end of every route, padded with the end node; # [K, P], counts # [K]."""
        inst, k_count = self.instance, self.instance.num_uavs
        counts = np.array([len(r) for r in self.routes])
        nodes = np.repeat(np.array([inst.end_node(k) for k in range(k_count)])[:, None], counts.max() + 2, 1)
        for k, route in enumerate(self.routes):
            nodes[k, 0] = inst.start_node(k)
            nodes[k, 1 : len(route) + 1] = route
        return nodes, counts

    def set_route(self, k: int, route: list[int]) -> None:
        """Make ``route`` UAV k's route (no checks)."""
        self.routes[k] = route
        self.load[k] = self.instance.demand[route].sum()
        self.length[k] = route_length(self.instance, k, route)
        if self.value is not None:
            self.value[k] = self.timed_value(k, route)
            self._times.pop(k, None)

    def fits(self, k: int, route: list[int]) -> bool:
        """Route ``route`` within UAV k's capacity and range, and on a timed mission its windows and
        endurance (timed only when the range and capacity hold)."""
        inst = self.instance
        load_ok = inst.demand[route].sum() <= inst.capacity[k] + TOLERANCE
        fits = bool(load_ok and route_length(inst, k, route) <= inst.range[k] + TOLERANCE)
        if fits and inst.timing is not None:
            return bool(np.isfinite(self.timed_value(k, route)))
        return fits

    def timed_value(self, k: int, route: list[int]) -> float:
        """The decayed prize ``sum p_i f_i(t_i)`` of UAV k flying ``route`` on a timed mission, -inf
        where it breaks a window or the endurance (:func:`models.timing.route_times`)."""
        line = route_times(self.instance, k, route)
        return float((self.instance.prize[route] * line.fraction).sum()) if line.feasible else -np.inf

    def times(self, k: int) -> RouteTimes:
        """Route k's timeline and forward time slack (:class:`models.timing.RouteTimes`), kept until
        the route changes; a timed mission."""
        if k not in self._times:
            self._times[k] = RouteTimes(self.instance, k, self.routes[k])
        return self._times[k]
