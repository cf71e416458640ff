"""Plan one mission request: WGS84 -> planning frame -> planner -> ground-checked routes -> summary.

Runs in a worker, never on the request path. The default planner is :data:`DEFAULT_PLANNER`:
``pyvrp`` had the best mean objective of every measured planner on N = 80..300, K = 6 at 3 s
(docs/benchmarks.md; 0.6-5.5 % ahead of ``kmeans+ortools``, Wilcoxon p < 0.05 at every size).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.problem import Instance, Plan, violations
from models.repair import repair_routes

from .geo import RANGE_MARGIN, fit_ranges, geodesic_m, make_frame, route_lonlat
from .no_fly import MissionAirspace, mission_airspace
from .schemas import MissionCreate

__all__ = [
    "DEFAULT_PLANNER",
    "LEARNED_ALLOCATION",
    "PlanOutcome",
    "VersionFile",
    "choose_planner",
    "plan_mission",
    "planner_time_limit",
    "served_planners",
]

#: Registered planners the service does not run: the research ablations, tied to their own weights
#: files, and the learned allocator's heuristic reference.
_NOT_SERVED = ("mcts+trans-nocurr", "mcts+trans-nova", "insertion+trans")


def served_planners() -> list[str]:
    """The planner names a mission may ask for."""
    from models.planners import planner_names

    return [name for name in planner_names() if name not in _NOT_SERVED]


#: The best planner measured so far at every size of docs/benchmarks.md: ``auto`` is ``pyvrp`` on
#: small missions and the decomposition planner on large ones (models/planners/auto.py).
DEFAULT_PLANNER = "auto"
#: The classical planner a learned one falls back to when no router weights exist.
_FALLBACK_ROUTER = "ortools"
#: The planners with the learned allocator (and the learned router), and the learned-router
#: planner with k-means allocation each falls back to when no allocator version is active.
LEARNED_ALLOCATION = {
    "greedy+trans": "kmeans+trans",
    "mcts+trans": "kmeans+trans",
    "mcts+trans-greedy": "kmeans+trans-greedy",
}


@dataclass(frozen=True)
class VersionFile:
    """A model version a mission plans with: its id, its name and its own weights file."""

    id: int
    name: str
    path: Path


@dataclass(frozen=True)
class PlanOutcome:
    """What a worker stores: the summary (JSON), routes as target ids per UAV id, and the version that
    planned it (``model_version_id``: the allocator's for the learned-allocation planners, the router's
    for ``<allocation>+trans``, None when no learned model ran)."""

    summary: dict
    routes: dict[str, list[str]]
    model_version_id: int | None = None


def planner_time_limit(time_budget_s: float, overhead_s: float) -> float:
    """Seconds the planner gets: the budget less the stated overhead, never under half the budget."""
    return max(time_budget_s - overhead_s, time_budget_s / 2)


def choose_planner(requested: str | None, router: object | None, allocator: object | None = None) -> str:
    """The planner that will run: the requested one, or :data:`DEFAULT_PLANNER`.

    ``router`` and ``allocator`` are the weights at hand (None: none). A learned-allocation planner
    (``mcts+trans``, ``greedy+trans``, ``mcts+trans-greedy``) without an allocator or a router falls
    back to k-means allocation with the learned router (:data:`LEARNED_ALLOCATION`); a learned-router
    planner without a router to the same allocation with OR-Tools routing.
    """
    name = requested or DEFAULT_PLANNER
    if name in LEARNED_ALLOCATION:
        if allocator is not None and router is not None:
            return name
        name = LEARNED_ALLOCATION[name]
    if "+trans" in name and router is None:
        return name.split("+")[0] + "+" + _FALLBACK_ROUTER
    return name


def _planner(name: str, router: VersionFile | None, allocator: VersionFile | None, device: str):
    from models.planners import get_planner

    if "+trans" not in name:
        return get_planner(name)
    if name in LEARNED_ALLOCATION:  # torch is imported here and below only
        from models.neural.alloc_planners import GreedyAllocPlanner, MCTSPlanner

        planner_cls = MCTSPlanner if name.startswith("mcts+") else GreedyAllocPlanner
        return planner_cls(
            name=name,
            pomo=name.endswith("+trans"),
            allocator_weights=allocator.path,
            router_weights=router.path,
            device=device,
        )
    from models.neural import TransformerRouter
    from models.planners.allocation import KMeansAllocator, RandomAllocator
    from models.planners.hierarchical import AllocateThenRoute

    allocation, routing = name.split("+")
    alloc = KMeansAllocator() if allocation == "kmeans" else RandomAllocator()
    return AllocateThenRoute(
        alloc, TransformerRouter(name=routing, pomo=routing == "trans", weights=router.path, device=device)
    )


def _versions_used(name: str, router: VersionFile | None, allocator: VersionFile | None) -> dict[str, VersionFile]:
    """The model versions planner ``name`` plans with, by kind; the planning one (recorded on the
    mission) first."""
    if name in LEARNED_ALLOCATION:
        return {"allocator": allocator, "router": router}
    return {"router": router} if "+trans" in name else {}


def plan_mission(
    request: MissionCreate,
    *,
    time_budget_s: float,
    overhead_s: float,
    seed: int,
    router: VersionFile | None = None,
    allocator: VersionFile | None = None,
    device: str = "auto",
    on_progress: Callable[[str, float | None], None] | None = None,
) -> PlanOutcome:
    """Plan ``request``; every route fits its UAV's capacity and, measured geodesically, its range.

    ``router`` and ``allocator`` are the model versions at hand (their files exist); the learned
    planners run on ``device`` (``auto``: CUDA when available). ``on_progress(phase, best_objective)``
    hears the phases (projection, planning, checks) and, from planners that report it (``decompose``,
    ``auto``), the best objective so far.
    """
    report = on_progress or (lambda phase, best=None: None)
    report("projection", None)
    t0 = time.perf_counter()
    targets = np.array([[t.lon, t.lat] for t in request.targets], dtype=float).reshape(-1, 2)
    depot = np.array([request.depot.lon, request.depot.lat])
    starts = np.array([[(u.start or request.depot).lon, (u.start or request.depot).lat] for u in request.fleet])
    ends = np.array([[(u.end or request.depot).lon, (u.end or request.depot).lat] for u in request.fleet])
    prize = np.array([t.prize for t in request.targets], dtype=float)
    demand = np.array([t.demand for t in request.targets], dtype=float)
    capacity = np.array([u.capacity for u in request.fleet], dtype=float)
    range_m = np.array([u.range_km * 1000.0 for u in request.fleet])

    # 1. WGS84 -> local metric frame -> unit planning frame (alpha per km -> per planning unit).
    frame = make_frame(np.vstack([depot[None, :], targets, starts, ends]))
    unit_km = frame.unit_m / 1000.0
    instance = Instance(
        depot=frame.to_planar(depot)[0],
        xy=frame.to_planar(targets),
        prize=prize,
        demand=demand,
        capacity=capacity,
        range=range_m / frame.unit_m / (1 + RANGE_MARGIN),
        start=frame.to_planar(starts),
        end=frame.to_planar(ends),
        alpha=request.alpha * unit_km,
        beta=request.beta,
    )
    # 1b. No-fly zones: every planner's instance.dist flies around them (Instance.dist_matrix).
    air = mission_airspace(request, frame)
    if air is not None:
        instance = instance.replace(dist_matrix=air.dist_matrix(instance))
    name = choose_planner(request.planner, router, allocator)
    used = _versions_used(name, router, allocator)
    limit = planner_time_limit(time_budget_s, overhead_s)
    if air is not None:  # the obstacle metric's time (~2 s at N = 1000, 20 zones) comes off the budget
        limit = planner_time_limit(max(time_budget_s - (time.perf_counter() - t0), 0.1), overhead_s)
    t1 = time.perf_counter()
    report(f"planning {name}", None)

    # 2. Plan in the frame; an infeasible plan is a planner bug, and the empty plan is the safe answer.
    if instance.num_targets == 0:
        plan = Plan.empty(instance, name)
    else:
        planner = _reporting(_planner(name, router, allocator, device), on_progress)
        plan = _solve(planner, name, instance, limit, seed, air is not None)
        if violations(instance, plan):
            plan = Plan.empty(instance, name)
    t2 = time.perf_counter()
    report("checks", None)

    # 3. Back on the ground: every route within its range geodesically, whatever the projection did
    #    (measured on the polyline flown around the zones when there are any).
    if air is None:
        routes = fit_ranges(plan.routes, targets, starts, ends, range_m, prize)
    else:
        routes = _fit_flown(air, plan.routes, targets, starts, ends, range_m, prize)
    summary = _summary(request, routes, targets, starts, ends, range_m, name, used, air, instance)
    t3 = time.perf_counter()
    summary["timings"] = {
        "projection_s": t1 - t0,
        "planner_s": t2 - t1,
        "planner_time_limit_s": limit,
        "checks_s": t3 - t2,
        "total_s": t3 - t0,
    }
    ids = [t.id for t in request.targets]
    planned_by = next(iter(used.values())).id if used else None
    return PlanOutcome(
        summary, {u.id: [ids[i] for i in r] for u, r in zip(request.fleet, routes, strict=True)}, planned_by
    )


def _reporting(planner, on_progress):
    """``planner`` with ``on_progress`` set where it takes one (a dataclass field of that name)."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(planner)} if dataclasses.is_dataclass(planner) else set()
    if on_progress is None or "on_progress" not in names:
        return planner
    return dataclasses.replace(planner, on_progress=on_progress)


def _solve(planner, name: str, instance: Instance, limit: float, seed: int, zones: bool) -> Plan:
    """``planner``'s plan; with zones, its routes repaired on the obstacle distances.

    The learned planners (``+trans``) read coordinates, not ``instance.dist``: they plan on the
    straight-line instance (so their own last check, on straight lines, keeps their routes) and
    :func:`models.repair.repair_routes` then drops the targets the detours put out of range.
    """
    if not zones:
        return planner.solve(instance, limit, seed)
    planned = planner.solve(instance.replace(dist_matrix=None) if "+trans" in name else instance, limit, seed)
    return Plan(repair_routes(instance, planned.routes), planned.planner, planned.wall_s)


def _fit_flown(air: MissionAirspace, routes, targets, starts, ends, range_m, prize):
    """:func:`app.airspace_io.fit_flown_ranges` on the mission's flown polylines."""
    from .airspace_io import fit_flown_ranges

    def stops(k, route):
        return route_lonlat(starts[k], targets, ends[k], route)

    return fit_flown_ranges(routes, stops, lambda a, b: air.flown(np.array([a, b])), range_m, prize)


def _summary(
    request, routes, targets, starts, ends, range_m, planner, used: dict[str, VersionFile], air=None, instance=None
) -> dict:
    """Objective terms, per-UAV figures and the unserved targets with their reasons (JSON-ready).

    With zones, each UAV's entry also keeps ``path``, the polyline flown ([lon, lat] pairs), for the
    GeoJSON (the API's UAVSummary does not show it).
    """
    ids = [t.id for t in request.targets]
    uavs, served = [], set()
    for k, (uav, route) in enumerate(zip(request.fleet, routes, strict=True)):
        line = route_lonlat(starts[k], targets, ends[k], route)
        if air is not None:
            line = air.flown(line)
        length_km = geodesic_m(line) / 1000.0 if route else 0.0
        load = float(sum(request.targets[i].demand for i in route))
        uavs.append(
            {
                "uav_id": uav.id,
                "targets": [ids[i] for i in route],
                "load": load,
                "capacity": uav.capacity,
                "usage": load / uav.capacity,
                "distance_km": length_km,
                "range_km": uav.range_km,
                "prize": float(sum(request.targets[i].prize for i in route)),
                **({"path": line.tolist()} if air is not None and route else {}),
            }
        )
        served.update(route)
    usage = np.array([u["usage"] for u in uavs])
    balance = float(usage.var())
    prize = float(sum(u["prize"] for u in uavs))
    distance = float(sum(u["distance_km"] for u in uavs))
    reasons = _unserved_reasons(request, targets, starts, ends, range_m, air, instance)
    return {
        "objective": prize - request.alpha * distance - request.beta * balance,
        "prize": prize,
        "distance_km": distance,
        "balance": balance,
        "served": len(served),
        "num_targets": len(ids),
        "uavs": uavs,
        "unserved": [{"target_id": ids[i], "reason": reasons[i]} for i in range(len(ids)) if i not in served],
        "planner": planner,
        "requested_planner": request.planner,
        "model_version": next(iter(used.values())).name if used else None,
        "model_versions": {kind: {"id": v.id, "name": v.name} for kind, v in used.items()},
    }


def _unserved_reasons(request, targets, starts, ends, range_m, air=None, instance=None) -> list[str]:
    """Per target: ``in_no_fly_zone`` (inside a zone, margin included), ``too_heavy`` (demand over every
    capacity), ``out_of_reach`` (no UAV that can carry it reaches it and gets back within range,
    geodesically, and with zones also around them), else ``not_chosen``."""
    from .geo import GEOD

    n, k = len(targets), len(request.fleet)
    if n == 0:
        return []
    # Round trips base -> target -> base, once per distinct pair of bases (fleets share depots).
    pairs, pair_of = np.unique(np.hstack([starts, ends]), axis=0, return_inverse=True)  # [P, 4], [K]
    lon, lat = np.repeat(targets[None, :, 0], len(pairs), 0), np.repeat(targets[None, :, 1], len(pairs), 0)
    _, _, out = GEOD.inv(np.repeat(pairs[:, :1], n, 1), np.repeat(pairs[:, 1:2], n, 1), lon, lat)
    _, _, back = GEOD.inv(lon, lat, np.repeat(pairs[:, 2:3], n, 1), np.repeat(pairs[:, 3:], n, 1))
    round_trip = (np.asarray(out) + np.asarray(back)).reshape(len(pairs), n)[np.ravel(pair_of)]  # [K, N]
    demand = np.array([t.demand for t in request.targets])
    capacity = np.array([u.capacity for u in request.fleet])
    carries = demand[None, :] <= capacity[:, None]
    reaches = round_trip <= range_m[:, None]
    in_zone = [None] * n
    if air is not None:
        in_zone = air.target_zones(targets)
        d = instance.dist  # [N + 2K, N + 2K], planning units around the zones
        nodes = np.arange(k)
        around = d[n + nodes][:, :n] + d[:n, n + k + nodes].T  # [K, N]
        reaches &= around <= instance.range[:, None] * (1 + RANGE_MARGIN)
    return [
        "in_no_fly_zone"
        if in_zone[i] is not None
        else "too_heavy"
        if not carries[:, i].any()
        else "out_of_reach"
        if not (carries[:, i] & reaches[:, i]).any()
        else "not_chosen"
        for i in range(n)
    ]
