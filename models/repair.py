"""Repair routes planned on other distances so that they hold on the instance's own (``instance.dist``).

A planner that reads coordinates instead of :attr:`models.problem.Instance.dist` (the learned
router's features, the learned allocator's environment, PyVRP's own matrix) plans on straight
lines; with an obstacle metric (``Instance.dist_matrix``) its routes can be too long once the
detours around no-fly zones count. :func:`repair_routes` makes them feasible again by dropping as
few targets as it can, instead of emptying the whole route as
:func:`models.planners.base.feasible_routes` does.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .problem import TOLERANCE, Instance, route_length

__all__ = ["repair_routes"]


def repair_routes(instance: Instance, routes: Sequence[Sequence[int]]) -> tuple[tuple[int, ...], ...]:
    """The routes made feasible on ``instance.dist``, dropping targets one at a time.

    Steps, per UAV k in fleet order:

    1. targets outside 0..N-1, and targets already flown by this or an earlier route, are dropped;
    2. while the route breaks UAV k's capacity Q_k or range L_k (with
       :data:`models.problem.TOLERANCE`), the target with the largest detour saving per unit of
       prize, ``(c(a, i) + c(i, b) - c(a, b)) / p_i``, is dropped (a and b its neighbours on the
       route, c = ``instance.dist``).

    The empty route always fits, so this terminates; a route that already fits is kept as it is.

    Parameters
    ----------
    instance
        The instance whose distances, capacities and ranges must hold.
    routes
        One route (target indices in visiting order) per UAV.
    """
    if len(routes) != instance.num_uavs:
        raise ValueError(f"{len(routes)} routes given but the fleet has {instance.num_uavs} UAVs.")
    seen: set[int] = set()
    repaired = []
    d = instance.dist
    for k, given in enumerate(routes):
        route = []
        for i in given:
            if 0 <= int(i) < instance.num_targets and int(i) not in seen:
                route.append(int(i))
                seen.add(int(i))
        while route and (
            route_length(instance, k, route) > instance.range[k] + TOLERANCE
            or instance.demand[route].sum() > instance.capacity[k] + TOLERANCE
        ):
            nodes = np.array([instance.start_node(k), *route, instance.end_node(k)])
            saving = d[nodes[:-2], nodes[1:-1]] + d[nodes[1:-1], nodes[2:]] - d[nodes[:-2], nodes[2:]]
            drop = int(np.argmax(saving / (instance.prize[route] + 1e-12)))
            seen.discard(route.pop(drop))
        repaired.append(tuple(route))
    return tuple(repaired)
