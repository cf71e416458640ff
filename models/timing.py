"""Time on a mission: UAV airspeed and endurance, hover times, windows, decaying value, wind.

This module is the one place the timing rule lives (docs/architecture.md, "Where a new thing
goes"). Every planner, move, repair and ground re-check asks it; none re-derives an arrival time.
Plain numpy; no planner and no neural code is imported.

The data: :class:`Timing`
-------------------------
An :class:`models.problem.Instance` may carry a :class:`Timing` (``instance.timing``); without one
(``None``, the default) time does not exist and every plan and objective is today's. Units: length
in the instance's own units (as ``range``), time in **minutes since the mission's start**. What this
module reads of an instance is named by :class:`TimedMission` (so it never imports
:mod:`models.problem`, which imports it).

The rule: :func:`timeline`
--------------------------
A route ``start base -> t_1 -> ... -> t_m -> end base`` is flown so:

* the UAV takes off at ``takeoff = max(ready_k, earliest_1 - travel(start, t_1))``: no earlier than
  its ready time, and late enough not to hover at its first stop;
* it arrives at stop j at ``arrival_j = departure_{j-1} + travel(t_{j-1}, t_j)`` and starts service
  at ``start_j = max(arrival_j, earliest_j)`` (it waits, airborne, for the window to open); the
  window holds if ``start_j <= latest_j``;
* it leaves after hovering ``service_j`` minutes: ``departure_j = start_j + service_j``;
* it lands at ``landing = departure_m + travel(t_m, end)``; its airborne time
  ``landing - takeoff`` (waiting included) must not exceed ``endurance_k``, and it must land by
  ``land_by_k`` (e.g. the base's closing time, or nightfall);
* target j yields ``prize_j * f_j(start_j)``, ``f_j`` its value curve (1 where it has none).

An empty route never takes off (airborne 0).

A leg's travel time is its length over the ground speed along the leg's straight heading:
with airspeed ``v`` and the wind's velocity ``w`` (the way the air moves), the UAV flying the track
``u`` (a unit vector) makes ``g = u.w + sqrt(v^2 - |w|^2 + (u.w)^2)`` over the ground, so a leg into
the wind is slower than the same leg back. A leg around no-fly zones is timed at the ground speed of
its straight heading (its length is the detour's).

Fast checks: :class:`RouteTimes`
--------------------------------
The forward time slack of Savelsbergh (1992): for each stop, how much later service there may
start without breaking a later window or the endurance. With it, whether a target fits between
two stops is O(1) (:meth:`RouteTimes.insertion_fits`), and the decayed value lost downstream is one
vectorised pass (:meth:`RouteTimes.insertion_value`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np

from .metric import Metric

__all__ = [
    "TIME_TOLERANCE",
    "LegMinutes",
    "RouteClock",
    "RouteTimes",
    "TimedMission",
    "Timeline",
    "Timing",
    "avalanche_curve",
    "ground_speed",
    "insertion_table",
    "minutes_for",
    "route_fits",
    "route_times",
    "timeline",
    "travel_minutes",
    "value_fraction",
    "wind_vector",
]

#: Slack on every time limit, minutes (about 6 microseconds), as ``models.problem.TOLERANCE``.
TIME_TOLERANCE = 1e-7


def wind_vector(speed: float, from_deg: float) -> np.ndarray:
    """The wind's velocity (east, north) from its speed and the direction it blows **from**
    (degrees clockwise from north, as a weather report says it): a 90 degree wind blows westward."""
    angle = np.radians(from_deg)
    return -float(speed) * np.array([np.sin(angle), np.cos(angle)])


def avalanche_curve() -> tuple[tuple[float, float], ...]:
    """Survival of buried avalanche victims against minutes (Falk, Brugger and Adler-Kastner, Nature
    1994): about 92 % at 15 min, 90 % at 18 min, about 30 % at 35 min, slowly falling after."""
    return ((0.0, 1.0), (15.0, 0.92), (18.0, 0.90), (35.0, 0.30), (90.0, 0.27), (130.0, 0.03))


@dataclass(frozen=True, eq=False)
class Timing:
    """A mission's time data, in the instance's length units and minutes since the mission's start.

    Parameters
    ----------
    speed
        Each UAV's cruise airspeed, length units per minute, shape (K,), > 0 and above the wind.
    endurance
        Each UAV's longest airborne time, minutes, shape (K,); ``inf``: none.
    ready
        The earliest take-off of each UAV, minutes, shape (K,) (0: the mission's start; a replan
        sets the time the plan is made).
    land_by
        The latest landing of each UAV, minutes, shape (K,); ``inf``: none.
    service
        Each target's hover / drop time, minutes, shape (N,).
    earliest, latest
        Each target's window for the start of service, minutes, shape (N,) (0 and ``inf``: none).
    half_life
        Each target's value half-life, minutes, shape (N,): ``f(t) = 0.5 ** (t / h)``; ``inf``: none.
    curves
        Piecewise-linear value tables by target index: ``{i: ((minutes, fraction), ...)}``, minutes
        increasing, fractions in [0, 1] and non-increasing; flat before the first and after the last
        point. A target with a table has no half-life.
    wind
        The wind's velocity (x, y) in length units per minute (:func:`wind_vector`); zero: calm.
    """

    speed: np.ndarray
    endurance: np.ndarray
    ready: np.ndarray
    land_by: np.ndarray
    service: np.ndarray
    earliest: np.ndarray
    latest: np.ndarray
    half_life: np.ndarray
    curves: dict[int, tuple[tuple[float, float], ...]]
    wind: np.ndarray

    @classmethod
    def of(
        cls,
        num_targets: int,
        num_uavs: int,
        *,
        speed: float | Sequence[float] = 1.0,
        endurance=np.inf,
        ready=0.0,
        land_by=np.inf,
        service=0.0,
        earliest=0.0,
        latest=np.inf,
        half_life=np.inf,
        curves: dict[int, Sequence[Sequence[float]]] | None = None,
        wind=(0.0, 0.0),
    ) -> Timing:
        """A timing with scalars broadcast to one value per UAV or target (the neutral defaults)."""
        n, k = int(num_targets), int(num_uavs)

        def per(value, size):
            return np.broadcast_to(np.asarray(value, dtype=float), (size,)).copy()

        return cls(
            speed=per(speed, k),
            endurance=per(endurance, k),
            ready=per(ready, k),
            land_by=per(land_by, k),
            service=per(service, n),
            earliest=per(earliest, n),
            latest=per(latest, n),
            half_life=per(half_life, n),
            curves={int(i): tuple((float(a), float(b)) for a, b in table) for i, table in (curves or {}).items()},
            wind=np.asarray(wind, dtype=float),
        )

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("speed", "endurance", "ready", "land_by", "service", "earliest", "latest", "half_life", "wind"):
            arr = np.array(getattr(self, name), dtype=float).reshape(-1)
            arr.setflags(write=False)
            set_(self, name, arr)
        k, n = len(self.speed), len(self.service)
        for name in ("endurance", "ready", "land_by"):
            if len(getattr(self, name)) != k:
                raise ValueError(f"timing {name} must have one value per UAV ({k}).")
        for name in ("earliest", "latest", "half_life"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"timing {name} must have one value per target ({n}).")
        if self.wind.shape != (2,) or not np.isfinite(self.wind).all():
            raise ValueError("wind must be a finite velocity (x, y).")
        calm = float(np.hypot(*self.wind))
        checks = [
            ("speed", np.isfinite(self.speed).all() and (self.speed > calm).all(), "finite and above the wind speed"),
            ("endurance", (self.endurance > 0).all() and not np.isnan(self.endurance).any(), "> 0 (inf: none)"),
            ("ready", np.isfinite(self.ready).all() and (self.ready >= 0).all(), "finite and >= 0"),
            ("land_by", (self.land_by >= self.ready).all() and not np.isnan(self.land_by).any(), ">= ready"),
            ("service", np.isfinite(self.service).all() and (self.service >= 0).all(), "finite and >= 0"),
            ("earliest", np.isfinite(self.earliest).all() and (self.earliest >= 0).all(), "finite and >= 0"),
            ("latest", (self.latest >= self.earliest).all() and not np.isnan(self.latest).any(), ">= earliest"),
            ("half_life", (self.half_life > 0).all() and not np.isnan(self.half_life).any(), "> 0 (inf: none)"),
        ]
        for name, ok, rule in checks:
            if not ok:
                raise ValueError(f"timing {name} must be {rule}.")
        curves = {}
        for i, table in self.curves.items():
            if not 0 <= int(i) < n:
                raise ValueError(f"value curve given for target {i} outside 0..{n - 1}.")
            points = np.array(table, dtype=float).reshape(-1, 2)
            t, f = points[:, 0], points[:, 1]
            if not (len(points) and np.isfinite(points).all() and (np.diff(t) > 0).all() and (t >= 0).all()):
                raise ValueError(f"value curve of target {i} must have finite minutes >= 0, increasing.")
            if not ((f >= 0).all() and (f <= 1).all() and (np.diff(f) <= 0).all()):
                raise ValueError(f"value curve of target {i} must have fractions in [0, 1], non-increasing.")
            if np.isfinite(self.half_life[int(i)]):
                raise ValueError(f"target {i} has both a half-life and a value curve.")
            curves[int(i)] = tuple((float(a), float(b)) for a, b in points)
        set_(self, "curves", curves)

    @cached_property
    def curve_index(self) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
        """Each target's distinct value curve (an index into the list; -1: none) and the curves as
        (minutes, fractions) arrays, so that targets sharing a curve are interpolated together."""
        tables: dict[tuple[tuple[float, float], ...], int] = {}
        which = np.full(len(self.service), -1)
        for i, table in self.curves.items():
            which[i] = tables.setdefault(table, len(tables))
        return which, [(np.asarray(t)[:, 0], np.asarray(t)[:, 1]) for t in tables]

    @property
    def decays(self) -> bool:
        """Whether any target's value falls with time."""
        return bool(self.curves) or bool(np.isfinite(self.half_life).any())

    @property
    def windows(self) -> bool:
        """Whether any target has a window narrower than [0, inf)."""
        return bool((self.earliest > 0).any() or np.isfinite(self.latest).any())

    def restrict(self, targets: np.ndarray, uavs: np.ndarray) -> Timing:
        """The timing of a sub-instance over ``targets`` and ``uavs`` (indices, in their new order)."""
        targets = np.asarray(targets, dtype=int).reshape(-1)
        uavs = np.asarray(uavs, dtype=int).reshape(-1)
        local = {int(i): j for j, i in enumerate(targets)}
        return Timing(
            speed=self.speed[uavs],
            endurance=self.endurance[uavs],
            ready=self.ready[uavs],
            land_by=self.land_by[uavs],
            service=self.service[targets],
            earliest=self.earliest[targets],
            latest=self.latest[targets],
            half_life=self.half_life[targets],
            curves={local[i]: table for i, table in self.curves.items() if i in local},
            wind=self.wind,
        )


class TimedMission(Protocol):
    """What this module reads of a mission: :class:`models.problem.Instance` is one.

    ``timing`` (None: untimed), ``metric`` (the leg lengths over the N + 2K nodes), ``points`` (the
    nodes' coordinates, (N + 2K, 2), for the legs' headings), ``prize`` (per target, (N,)) and the
    node ids of UAV k's start and end base.
    """

    @property
    def timing(self) -> Timing | None: ...

    @property
    def metric(self) -> Metric: ...

    @property
    def points(self) -> np.ndarray: ...

    @property
    def prize(self) -> np.ndarray: ...

    def start_node(self, k: int) -> int: ...

    def end_node(self, k: int) -> int: ...


def value_fraction(timing: Timing, targets: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``f_i(t)`` for each target of ``targets`` at its time ``t`` (minutes; arrays of one shape):
    ``0.5 ** (t / half_life)``, or the target's value curve interpolated (flat before its first and
    after its last point), one ``np.interp`` per distinct curve."""
    targets = np.asarray(targets, dtype=int)
    t = np.asarray(t, dtype=float)
    frac = np.exp2(-t / timing.half_life[targets])  # inf half-life -> 2**0 = 1
    if timing.curves and targets.size:
        which, tables = timing.curve_index
        curve, flat_t, flat = which[targets.reshape(-1)], t.reshape(-1), frac.reshape(-1).copy()
        for c in np.unique(curve[curve >= 0]):
            (rows,) = np.nonzero(curve == c)
            minutes, fractions = tables[int(c)]
            flat[rows] = np.interp(flat_t[rows], minutes, fractions)
        frac = flat.reshape(t.shape)
    return frac


def ground_speed(airspeed: np.ndarray, wind: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Ground speed along unit headings ``heading`` [..., 2] at ``airspeed`` [...] in wind ``wind`` (2,)."""
    along = heading @ wind  # [...]
    return along + np.sqrt(airspeed**2 - float(wind @ wind) + along**2)


def travel_minutes(instance: TimedMission, uav: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minutes UAV ``uav`` takes from node ``a[i]`` to node ``b[i]`` (integer arrays of one shape).

    The length comes from ``instance.metric``, the heading from the straight line between the
    nodes' points (a leg of length 0 takes 0 minutes).
    """
    timing = instance.timing
    assert timing is not None, "travel_minutes needs a timed instance"
    a, b = np.asarray(a, dtype=int), np.asarray(b, dtype=int)
    length = np.asarray(instance.metric.pairs(a, b), dtype=float)
    return minutes_for(length, instance.points[b] - instance.points[a], timing.speed[uav], timing.wind)


def minutes_for(length: np.ndarray, chord: np.ndarray, airspeed: float, wind: np.ndarray) -> np.ndarray:
    """Minutes to fly legs of ``length`` [...] along the straight ``chord`` vectors [..., 2] (which
    give only the heading) at ``airspeed`` in ``wind``; the one conversion of length to time."""
    length = np.asarray(length, dtype=float)
    chord = np.asarray(chord, dtype=float)
    norm = np.hypot(chord[..., 0], chord[..., 1])
    heading = chord / np.where(norm > 0, norm, 1.0)[..., None]
    speed = ground_speed(np.asarray(airspeed, dtype=float), wind, heading)
    speed = np.where(norm > 0, speed, float(airspeed))  # no heading: still air (only a 0-length leg)
    return length / speed


@dataclass(frozen=True)
class Timeline:
    """One route flown by the rule of this module; every time in minutes since the mission's start.

    ``arrival``, ``start`` (of service), ``departure`` and ``fraction`` (of the prize collected)
    have one value per stop; ``late`` lists the stops whose window closed before service could
    start (positions on the route).
    """

    takeoff: float
    arrival: np.ndarray
    start: np.ndarray
    departure: np.ndarray
    landing: float
    fraction: np.ndarray
    late: tuple[int, ...]
    endurance: float
    land_by: float = np.inf

    @property
    def airborne(self) -> float:
        """Minutes from take-off to landing, waiting included (0 for an empty route)."""
        return self.landing - self.takeoff

    @property
    def wait(self) -> np.ndarray:
        """Minutes waited at each stop for its window to open."""
        return self.start - self.arrival

    def with_fraction(self, fraction: np.ndarray) -> Timeline:
        """The same timeline with each stop's fraction of its prize collected."""
        return dataclasses.replace(self, fraction=np.asarray(fraction, dtype=float))

    @property
    def feasible(self) -> bool:
        """Every window held, the airborne time within the endurance and the landing in time."""
        return (
            not self.late
            and self.airborne <= self.endurance + TIME_TOLERANCE
            and self.landing <= self.land_by + TIME_TOLERANCE
        )


def timeline(
    travel: np.ndarray,
    service: np.ndarray,
    earliest: np.ndarray,
    latest: np.ndarray,
    ready: float,
    endurance: float = np.inf,
    land_by: float = np.inf,
) -> Timeline:
    """The rule of this module on one route's numbers: ``travel`` [m + 1] minutes per leg (start base
    to the first stop, ..., the last stop to the end base), and per stop [m] its ``service``,
    ``earliest`` and ``latest``. The fractions are left at 1 (:func:`route_times` fills them)."""
    travel = np.asarray(travel, dtype=float)
    m = len(service)
    if m == 0:
        empty = np.zeros(0)
        return Timeline(float(ready), empty, empty, empty, float(ready), empty, (), float(endurance), np.inf)
    takeoff = max(float(ready), float(earliest[0]) - float(travel[0]))
    arrival, start, departure = np.empty(m), np.empty(m), np.empty(m)
    clock = takeoff
    for j in range(m):  # the forward pass: arrive, wait for the window, hover
        clock += travel[j]
        arrival[j] = clock
        clock = max(clock, earliest[j])
        start[j] = clock
        clock += service[j]
        departure[j] = clock
    late = tuple(int(j) for j in np.flatnonzero(start > np.asarray(latest) + TIME_TOLERANCE))
    landing = clock + float(travel[m])
    return Timeline(takeoff, arrival, start, departure, landing, np.ones(m), late, float(endurance), float(land_by))


def route_times(instance: TimedMission, uav: int, route: Sequence[int] | np.ndarray) -> Timeline:
    """UAV ``uav``'s ``route`` (target indices) on ``instance`` flown by the rule of this module."""
    timing = instance.timing
    assert timing is not None, "route_times needs a timed instance"
    stops = np.asarray(route, dtype=int).reshape(-1)
    nodes = np.r_[instance.start_node(uav), stops, instance.end_node(uav)]
    line = RouteClock.of(instance, uav, stops).line(nodes, np.arange(stops.size))
    if timing.decays and stops.size:
        line = line.with_fraction(value_fraction(timing, stops, line.start))
    return line


#: ``minutes(a, b)``: the minutes of each leg from node ``a[i]`` to node ``b[i]`` (integer arrays of
#: one shape), e.g. :func:`travel_minutes` bound to an instance and a UAV, or geodesic legs.
LegMinutes = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class RouteClock:
    """What times one route whose stops are given as node ids: the leg minutes, and per *position*
    of the route (as ``prize`` and ``demand`` in :func:`models.repair.drop_until_feasible`) each
    stop's service, earliest and latest; the UAV's ready time and endurance."""

    minutes: LegMinutes
    service: np.ndarray
    earliest: np.ndarray
    latest: np.ndarray
    ready: float = 0.0
    endurance: float = np.inf
    land_by: float = np.inf

    @classmethod
    def of(cls, instance: TimedMission, uav: int, route: Sequence[int] | np.ndarray) -> RouteClock:
        """The clock of UAV ``uav`` flying ``route`` (target indices) on ``instance.metric``."""
        timing = instance.timing
        assert timing is not None, "RouteClock.of needs a timed instance"
        stops = np.asarray(route, dtype=int).reshape(-1)

        def minutes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return travel_minutes(instance, uav, a, b)

        return cls(
            minutes,
            timing.service[stops],
            timing.earliest[stops],
            timing.latest[stops],
            float(timing.ready[uav]),
            float(timing.endurance[uav]),
            float(timing.land_by[uav]),
        )

    def line(self, nodes: np.ndarray, kept: np.ndarray) -> Timeline:
        """The timeline of the stops at positions ``kept`` (``nodes``: their ids with the start base
        first and the end base last)."""
        travel = self.minutes(nodes[:-1], nodes[1:]) if len(kept) else np.zeros(1)
        return timeline(
            travel, self.service[kept], self.earliest[kept], self.latest[kept], self.ready, self.endurance, self.land_by
        )


def route_fits(instance: TimedMission, uav: int, route: Sequence[int] | np.ndarray) -> bool:
    """Whether ``route`` meets UAV ``uav``'s windows and endurance (True on an untimed instance;
    range and capacity are :func:`models.problem.violations`' own)."""
    if instance.timing is None:
        return True
    return route_times(instance, uav, route).feasible


class RouteTimes:
    """One route's timeline with its forward time slack, for O(1) insertion checks.

    A delay of ``d`` minutes on arriving at stop j delays the start of each stop q >= j by
    ``max(0, d - (wait_j + ... + wait_q))``: the waits absorb it. ``slack[j]`` (j = 0..m; m: the
    landing) is the largest such delay that keeps every window from j on and the endurance:
    ``slack[j] = min over q >= j of (headroom_q + wait_j + ... + wait_q)``, with ``headroom_q =
    latest_q - start_q`` and, for the landing, the endurance left or the time to ``land_by``,
    whichever is less (no wait after the last stop).

    Parameters
    ----------
    instance, uav, route
        The timed instance, the UAV and its route (target indices).
    """

    def __init__(self, instance: TimedMission, uav: int, route: Sequence[int] | np.ndarray) -> None:
        timing = instance.timing
        assert timing is not None, "RouteTimes needs a timed instance"
        self.instance, self.uav = instance, int(uav)
        self.route = np.asarray(route, dtype=int).reshape(-1)
        self.line = route_times(instance, uav, self.route)
        waited = np.r_[0.0, np.cumsum(self.line.wait)]  # [m + 1]: waits of the stops before j
        landing_room = min(self.line.endurance - self.line.airborne, self.line.land_by - self.line.landing)
        headroom = np.r_[timing.latest[self.route] - self.line.start, landing_room]
        bound = headroom + np.r_[waited[1:], waited[-1]]  # [m + 1]: headroom_q + waits through q
        self.slack = np.minimum.accumulate(bound[::-1])[::-1] - waited  # [m + 1]

    def insertion_fits(self, target: int, position: int) -> bool:
        """Whether ``target`` flown between stops ``position - 1`` and ``position`` (0: first; m:
        last) keeps every window, the endurance and the landing time (:func:`insertion_table`)."""
        return bool(np.isfinite(insertion_table(self, [target], [position])[0, 0]))

    def insertion_value(self, target: int, position: int) -> float:
        """The decayed prize gained by flying ``target`` at ``position``: its own ``p f(start)`` less
        what the later stops lose by starting later; -inf where it does not fit (:func:`insertion_table`)."""
        return float(insertion_table(self, [target], [position])[0, 0])


def insertion_table(times: RouteTimes, targets, positions=None) -> np.ndarray:
    """The decayed prize gained by flying each of ``targets`` (U target indices, none on the route)
    at each of ``positions`` (P of 0..m; None: all) of ``times.route``, # [U, P]; -inf where the
    insertion breaks a window, the endurance or the landing time. The one insertion evaluator.

    For target i flown between stops p - 1 and p:

    * it starts service at ``start = max(depart_{p-1} + t(prev, i), earliest_i)``, ``depart_{-1}``
      the take-off ``max(ready, earliest_i - t(start base, i))`` (a new first stop moves it);
    * the arrival at the next stop (or the landing) moves by ``delay = start + service_i +
      t(i, next) - arrival_p``, and the start of each later stop q by ``max(0, delay - (wait_p +
      ... + wait_q))``;
    * it fits if ``start <= latest_i`` and, for p >= 1, ``delay <= slack_p`` (O(1)); at p = 0 the
      take-off moves, so the later windows, the endurance and the landing are checked directly;
    * it gains ``p_i f_i(start) - sum over q >= p of p_q (f_q(start_q) - f_q(start_q + shift_q))``.
    """
    ins, timing, k = times.instance, times.instance.timing, times.uav
    assert timing is not None
    route, line = times.route, times.line
    m, targets = len(route), np.asarray(targets, dtype=int).reshape(-1)
    pos = np.arange(m + 1) if positions is None else np.asarray(positions, dtype=int).reshape(-1)  # [P]
    nodes = np.r_[ins.start_node(k), route, ins.end_node(k)]  # [m + 2]
    shape = (targets.size, pos.size)
    target = np.broadcast_to(targets[:, None], shape)  # [U, P]
    leg_in = travel_minutes(ins, k, np.broadcast_to(nodes[pos], shape), target)  # prev -> i
    leg_out = travel_minutes(ins, k, target, np.broadcast_to(nodes[pos + 1], shape))  # i -> next
    earliest, latest = timing.earliest[target], timing.latest[target]  # [U, P]
    # 1. The start of service at i and the delay it puts on the next stop (or the landing).
    takeoff = np.maximum(float(timing.ready[k]), earliest - leg_in)  # [U, P]: used where p = 0
    depart = np.where(pos == 0, takeoff, np.r_[0.0, line.departure][pos])
    start = np.maximum(depart + leg_in, earliest)  # [U, P]
    delay = start + timing.service[target] + leg_out - np.r_[line.arrival, line.landing][pos]
    fits = start <= latest + TIME_TOLERANCE
    fits &= (pos == 0) | (delay <= times.slack[pos] + TIME_TOLERANCE)
    # 2. At p = 0 the take-off moves: the later windows, the endurance and the landing, directly.
    waited = np.cumsum(line.wait)  # [m]: waits of stops 0..q
    first = np.flatnonzero(pos == 0)
    if first.size:
        d0 = delay[:, first]  # [U, F]
        shift0 = np.maximum(0.0, d0[..., None] - waited)  # [U, F, m]
        on_time = (line.start + shift0 <= timing.latest[route] + TIME_TOLERANCE).all(axis=-1)
        landing = line.landing + np.maximum(0.0, d0 - (waited[-1] if m else 0.0))  # [U, F]
        ok = on_time & (landing - takeoff[:, first] <= timing.endurance[k] + TIME_TOLERANCE)
        fits[:, first] &= ok & (landing <= timing.land_by[k] + TIME_TOLERANCE)
    # 3. The value: i's own decayed prize less what the later stops lose by starting later.
    value = np.full(shape, -np.inf)
    value[fits] = ins.prize[target[fits]] * value_fraction(timing, target[fits], start[fits])
    if timing.decays and m and fits.any():
        value[fits] -= _downstream_loss(times, delay[fits], pos[np.nonzero(fits)[1]])
    return value


def _downstream_loss(times: RouteTimes, delay: np.ndarray, position: np.ndarray) -> np.ndarray:
    """The decayed prize the stops at and after ``position[j]`` lose when the arrival there comes
    ``delay[j]`` minutes later (# [F] for F insertions)."""
    ins, timing, line, route = times.instance, times.instance.timing, times.line, times.route
    assert timing is not None
    waited = np.cumsum(line.wait)  # [m]
    before = np.r_[0.0, waited][position]  # [F]: waits of the stops before position
    later = np.arange(len(route))[None, :] >= position[:, None]  # [F, m]: the stops it delays
    shift = np.where(later, np.maximum(0.0, delay[:, None] - (waited[None, :] - before[:, None])), 0.0)
    rows, q = np.nonzero(shift > 0)  # every (insertion, delayed stop), in one value_fraction call
    later_fraction = value_fraction(timing, route[q], line.start[q] + shift[rows, q])
    return np.bincount(rows, ins.prize[route[q]] * (line.fraction[q] - later_fraction), minlength=len(delay))
