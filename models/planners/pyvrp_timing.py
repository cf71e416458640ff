"""A timed mission (``Instance.timing``) in PyVRP's own terms: durations, windows, endurance, value tiers.

:mod:`models.planners.pyvrp_planner` calls this module only when ``instance.timing`` is set; an
untimed mission's PyVRP model is untouched.

Integer time
------------
PyVRP counts time in integers (:class:`Clock`): ``s`` units a minute, ``s`` = PyVRP's distance
scale times the fleet's mean airspeed, so that a minute of flight weighs as much as its length
(with 1000 units a minute instead, PyVRP's time-warp penalty was too weak against prizes: on the
TOPTW files c101, r101, rc101 with one UAV at 3 s it collected 210, 118, 129 where the optima are
320, 198, 219; with this clock it found all three). Every duration is rounded **up** and every
deadline **down**, so that PyVRP's clock never runs ahead of the rule of :mod:`models.timing`:

* leg ``a -> b`` of UAV k: ``ceil(s * travel_minutes(k, a, b))`` (wind makes it asymmetric, the
  airspeed makes it the UAV's own: one duration matrix, a PyVRP *profile*, per airspeed);
* target i: ``service_duration = ceil(s * service_i)``, ``tw_early = ceil(s * earliest_i)``,
  ``tw_late = floor(s * latest_i)``;
* UAV k: ``tw_early = ceil(s * ready_k)`` (the earliest take-off), ``tw_late = floor(s * land_by_k)``
  (the latest landing), ``shift_duration = floor(s * endurance_k)`` (the longest airborne time).

By induction along a route, each start of service by the rule is at most PyVRP's over ``s``, so a
window or a landing time PyVRP keeps is kept. (The roundings allow ``1e-6`` unit of float noise,
1e-9 minutes a leg, well inside :data:`models.timing.TIME_TOLERANCE` over a route.) The one
difference: PyVRP takes off as late as the windows allow, so that it waits as little as possible,
while the rule takes off as soon as the first stop allows and waits airborne at later stops; a
route with a wait after its first stop may then fit PyVRP's endurance but not the rule's. Each
such route is first reordered (:func:`models.search.relocate.resequence`: flown in reverse it
often fits), then the repair (:func:`models.repair.repair_routes`), the judge, drops what still
breaks the rule, and the exact post-optimisation (:func:`models.search.relocate.improve`)
refills the room.

Decaying value as tiers
-----------------------
PyVRP's prize is a constant. A target whose value decays (a half-life or a value curve) becomes a
few copies at its place, a mutually exclusive optional :class:`pyvrp.ClientGroup`: copy j may
start service no later than its deadline ``t_j`` and is worth ``p_i f_i(t_j)``, a lower bound on
what it yields there (``f_i`` does not increase), exact at the deadline. Deadlines are chosen so
that the value falls by at most ``step`` within a tier (:func:`value_tiers`); the last copy has the
target's own window and its value at the mission's horizon. PyVRP then serves each such target in
the tightest tier its route allows, and the exact decayed J is left to the post-optimisation.

Tiers multiply the clients (900 at N = 300 with half of the targets decaying), and the search
starves on large missions; there each target is one client worth its whole prize (``value="decay"``),
and the order and the trade of targets are left to the post-optimisation in the exact J.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..problem import Instance
from ..timing import minutes_for, travel_minutes, value_fraction

__all__ = [
    "Clock",
    "TimedClients",
    "duration_matrices",
    "earliest_start",
    "timed_clients",
    "value_tiers",
    "vehicle_times",
]

#: PyVRP units of float noise forgiven by the roundings.
_NOISE = 1e-6
#: Largest value PyVRP accepts (``pyvrp.constants.MAX_VALUE``); ``inf`` deadlines are left unset.
_MAX_VALUE = 2**44
#: Points of the grid on which a target's value curve is cut into tiers.
_GRID = 257


@dataclass(frozen=True)
class Clock:
    """Minutes as PyVRP integers: ``scale`` units a minute, durations rounded up, deadlines down."""

    scale: float

    @classmethod
    def of(cls, instance: Instance, distance_scale: float) -> Clock:
        """The clock of ``instance`` beside PyVRP's ``distance_scale`` units per length unit: a
        minute of flight at the fleet's mean airspeed is as many units as its length (so PyVRP's
        penalties on time warp and on excess distance have the same force)."""
        assert instance.timing is not None
        return cls(distance_scale * float(np.mean(instance.timing.speed)))

    def up(self, minutes) -> np.ndarray:
        """Minutes as PyVRP units, rounded up (durations, earliest times)."""
        return np.ceil(np.asarray(minutes, dtype=float) * self.scale - _NOISE)

    def down(self, minutes) -> np.ndarray:
        """Minutes as PyVRP units, rounded down (deadlines, endurance)."""
        return np.floor(np.asarray(minutes, dtype=float) * self.scale + _NOISE)

    def limit(self, minutes: float) -> int | None:
        """``floor(scale * minutes)`` where finite and within PyVRP's range, else None (unbounded)."""
        units = float(self.down(minutes))
        return int(units) if math.isfinite(units) and units < _MAX_VALUE else None


def horizon(instance: Instance) -> float:
    """A finite bound on every start of service, minutes: the fleet's latest landing (by ``land_by``
    and the endurance), or, where neither binds, the latest window opening plus the longest flight
    a range allows at the slowest ground speed plus every hover."""
    t = instance.timing
    assert t is not None
    by_uav = np.minimum(t.land_by, t.ready + t.endurance)
    if np.isfinite(by_uav).all():
        return float(by_uav.max())
    slowest = t.speed - float(np.hypot(*t.wind))  # > 0: the speed is above the wind
    flight = float((instance.range / slowest).max())
    opens = float(max(t.ready.max(), t.earliest.max(initial=0.0)))
    return float(min(by_uav.max(), opens + flight + float(t.service.sum())))


def value_tiers(instance: Instance, step: float = 0.1, max_tiers: int = 8) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per target, its tiers' deadlines (minutes; the last one its ``latest``, maybe ``inf``) and
    value fractions (non-increasing): one tier ``(latest, 1)`` for a target whose value does not decay.

    A decaying target's value ``f`` is sampled from its earliest possible start ``e`` (its window's
    opening or the first arrival of any UAV) to the horizon ``H`` (its ``latest`` or
    :func:`horizon`); each tier ends at the last sample at which ``f`` has fallen by at most
    ``step`` since the tier began. ``step`` doubles until at most ``max_tiers`` tiers remain.
    """
    t = instance.timing
    assert t is not None
    n = instance.num_targets
    flat = [(np.array([t.latest[i]]), np.ones(1)) for i in range(n)]
    decaying = np.isfinite(t.half_life)
    decaying[list(t.curves)] = True
    if not decaying.any():
        return flat
    open_ = earliest_start(instance)  # [N]
    end = np.minimum(t.latest, horizon(instance))
    for i in np.flatnonzero(decaying & (open_ > end)):  # no start before the horizon: its value there
        flat[i] = (np.array([t.latest[i]]), value_fraction(t, np.array([i]), open_[i : i + 1]))
    for i in np.flatnonzero(decaying & (open_ <= end)):
        grid = np.linspace(open_[i], end[i], _GRID)
        f = value_fraction(t, np.full(_GRID, i), grid)
        size = step
        while (cut := _cuts(f, size)).size > max_tiers:
            size *= 2
        deadlines = grid[cut]
        deadlines[-1] = t.latest[i]
        flat[i] = (deadlines, f[cut])
    return flat


def earliest_start(instance: Instance) -> np.ndarray:
    """Per target, its earliest possible start of service, minutes: its window's opening or the
    first arrival of any UAV flying straight to it from its start, whichever is later."""
    t = instance.timing
    assert t is not None
    n = instance.num_targets
    targets = np.arange(n)
    first = np.min(
        [
            t.ready[k] + travel_minutes(instance, k, np.full(n, instance.start_node(k)), targets)
            for k in range(instance.num_uavs)
        ],
        axis=0,
    )
    return np.maximum(t.earliest, first)


def _cuts(f: np.ndarray, step: float) -> np.ndarray:
    """Indices ending the tiers of the non-increasing samples ``f``: each tier spans a fall of at most ``step``."""
    cuts, begin = [], 0
    while begin < len(f):
        last = int(np.searchsorted(-f, -(f[begin] - step), side="right")) - 1  # last sample >= f[begin] - step
        last = max(last, begin)
        cuts.append(last)
        begin = last + 1
    return np.array(cuts, dtype=int)


@dataclass(frozen=True)
class TimedClients:
    """PyVRP's clients of a timed mission: ``target[c]`` is client c's target, ``groups`` the client
    lists of the decaying targets' tiers (one mutually exclusive group each), ``tiers[i]`` target i's
    clients by increasing deadline and ``deadline[c]`` client c's (minutes)."""

    clients: list
    groups: list
    target: np.ndarray
    tiers: list[list[int]]
    deadline: np.ndarray

    def client_for(self, target: int, start: float) -> int:
        """The client of ``target``'s tightest tier whose deadline a start of service at ``start`` meets."""
        tiers = self.tiers[target]
        for c in tiers:
            if start <= self.deadline[c]:
                return c
        return tiers[-1]


def timed_clients(
    instance: Instance,
    pyvrp,
    clock: Clock,
    location: np.ndarray,
    deliveries: list,
    prize_units: float,
    value: str = "tiers",
) -> TimedClients:
    """One PyVRP client per tier of each target (:func:`value_tiers`), at the target's ``location``,
    with its ``deliveries``, the target's hover time and window (the tier's deadline as its latest
    start) and prize ``rint(p_i f_tier * prize_units)`` (``value="tiers"``); with ``value="whole"``,
    or ``"decay"``, one client per target worth its whole prize."""
    t = instance.timing
    assert t is not None
    service, early = clock.up(t.service).astype(np.int64), clock.up(t.earliest).astype(np.int64)
    clients: list = []
    groups: list = []
    target: list[int] = []
    by_target: list[list[int]] = []
    deadline: list[float] = []
    if value == "tiers":
        values = value_tiers(instance)
    else:
        values = [(np.array([t.latest[i]]), np.ones(1)) for i in range(instance.num_targets)]
    for i, (deadlines, fractions) in enumerate(values):
        mine = []
        group = len(groups) if len(deadlines) > 1 else None
        for when, fraction in zip(deadlines, fractions, strict=True):
            late = clock.limit(when)
            mine.append(len(clients))
            clients.append(
                pyvrp.Client(
                    location=int(location[i]),
                    delivery=deliveries[i],
                    service_duration=int(service[i]),
                    tw_early=int(early[i]),
                    tw_late=_MAX_VALUE if late is None else late,
                    prize=int(np.rint(instance.prize[i] * fraction * prize_units)),
                    required=False,
                    group=group,
                )
            )
            target.append(i)
            deadline.append(float(when))
        if group is not None:
            groups.append(pyvrp.ClientGroup(mine, required=False))
        by_target.append(mine)
    return TimedClients(clients, groups, np.array(target, dtype=int), by_target, np.array(deadline))


def duration_matrices(
    instance: Instance, nodes: np.ndarray, clock: Clock, lengths: np.ndarray | None = None
) -> tuple[list[np.ndarray], list[int]]:
    """PyVRP duration matrices over ``nodes`` (mission node ids, in PyVRP's location order), one per
    distinct airspeed, and each UAV's profile (index of its matrix); UAVs of one airspeed share one.

    ``lengths`` (``instance.metric.matrix(nodes)``, computed when not given) and the chords between
    the nodes' points are taken once; each airspeed is then one :func:`models.timing.minutes_for`
    call over the whole matrix (the leg ``a -> b`` as :func:`models.timing.travel_minutes` times it).
    """
    t = instance.timing
    assert t is not None
    nodes = np.asarray(nodes, dtype=int).reshape(-1)
    speeds, profile = np.unique(t.speed, return_inverse=True)
    length = instance.metric.matrix(nodes) if lengths is None else np.asarray(lengths, dtype=float)
    points = instance.points[nodes]
    chord = points[None, :, :] - points[:, None, :]  # [a, b]: points[b] - points[a]
    matrices = []
    for speed in speeds:
        units = clock.up(minutes_for(length, chord, float(speed), t.wind))
        if units.max(initial=0) >= _MAX_VALUE:
            raise ValueError("travel times are too long for PyVRP at this clock's units per minute.")
        matrix = units.astype(np.int64)
        np.fill_diagonal(matrix, 0)
        matrices.append(matrix)
    return matrices, [int(p) for p in np.asarray(profile).reshape(-1)]


def vehicle_times(instance: Instance, k: int, clock: Clock) -> dict:
    """UAV k's PyVRP vehicle-type time fields: earliest take-off, latest landing, longest airborne time."""
    timing = instance.timing
    assert timing is not None
    fields: dict = {"tw_early": int(clock.up(timing.ready[k]))}
    if (late := clock.limit(timing.land_by[k])) is not None:
        fields["tw_late"] = late
    if (endurance := clock.limit(timing.endurance[k])) is not None:
        fields["shift_duration"] = endurance
    return fields
