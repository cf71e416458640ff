"""Allocate-then-route planners: the paper's factorial baselines (Section 5.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..problem import Instance, Plan
from ..repair import repair_routes
from .base import Allocator, BatchRouter, Deadline, Router, polish_share, solve_polished

__all__ = ["AllocateThenRoute"]

#: Share of the time left that routing may spend, keeping a margin for the rest.
_TIME_SAFETY = 0.95
#: Seconds a UAV's routing gets at the least, however little time is left.
_MIN_ROUTE_S = 1e-3


@dataclass(frozen=True)
class AllocateThenRoute:
    """Allocate targets to UAVs, then route each UAV over its own targets.

    Targets given to the virtual agent, and targets a router leaves out, stay
    unserved. The time left is shared evenly over the UAVs still to route, so
    time a router does not use passes to the next one. A :class:`BatchRouter`
    routes all UAVs in one call instead.

    ``polish`` > 0 keeps that share of the time limit for :func:`models.search.polish.polish_plan`
    after the routing (which may use the rest, and whatever the routing leaves unused);
    ``label`` names such a planner (e.g. ``kmeans+trans:polish=0.5``).
    """

    allocator: Allocator
    router: Router
    polish: float = 0.0
    label: str = ""

    def __post_init__(self) -> None:
        polish_share(self.polish)

    @property
    def name(self) -> str:
        """``label``, else ``<allocator>+<router>``, e.g. ``kmeans+ortools``."""
        return self.label or f"{self.allocator.name}+{self.router.name}"

    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan within ``time_limit`` seconds."""
        return solve_polished(self._route, instance, time_limit, seed, self.polish, self.name)

    def _route(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """Allocation, then routing, within ``time_limit`` seconds."""
        deadline = Deadline(time_limit)
        rng = np.random.default_rng(seed)
        # 1. Allocation: one label per target, -1 for the virtual agent.
        labels = self.allocator.allocate(instance, rng)
        route_seeds = rng.integers(2**31 - 1, size=instance.num_uavs)
        # 2. Routing: each UAV over its own targets -- in one call for a batch router,
        #    else one UAV at a time, sharing the time left.
        jobs = [(k, np.flatnonzero(labels == k)) for k in range(instance.num_uavs)]
        if isinstance(self.router, BatchRouter):
            busy = [(k, targets) for k, targets in jobs if targets.size]
            routed = self.router.route_batch(instance, busy, deadline.left() * _TIME_SAFETY, int(route_seeds[0]))
            by_uav = dict(zip((k for k, _ in busy), routed, strict=True))
            routes = [by_uav.get(k, ()) for k in range(instance.num_uavs)]
        else:
            routes = []
            for k, targets in jobs:
                # At least _MIN_ROUTE_S each: with the time gone (a slow first import, a loaded
                # machine) a router still returns its quickest route (OR-Tools: the greedy's).
                share = max(deadline.left() * _TIME_SAFETY / (instance.num_uavs - k), _MIN_ROUTE_S)
                if targets.size == 0:
                    routes.append(())
                else:
                    routes.append(self.router.route(instance, k, targets, share, int(route_seeds[k])))
        # 3. The plan, with every route rechecked in real arithmetic (models.repair).
        return Plan(repair_routes(instance, routes), self.name, deadline.elapsed())
