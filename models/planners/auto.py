"""``auto``: the planner that measured best for a mission of this size.

Measured on the development machine (2 cores; docs/benchmarks.md, "Large
missions"): below ``large_targets`` targets PyVRP on the whole mission is the
best planner we have; from there on it stalls, and the decomposition planner
(:mod:`models.planners.decompose`) is ahead at equal wall time.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..problem import Instance, Plan
from .base import Planner

__all__ = ["AutoPlanner"]


@dataclass(frozen=True)
class AutoPlanner:
    """PyVRP for small missions, decomposition for large ones.

    Parameters
    ----------
    name
        Registry name of the planner.
    large_targets
        Missions with at least this many targets go to ``decompose``; smaller ones to
        ``pyvrp``. Must be >= 1.
    workers
        Worker processes of ``decompose`` (see
        :class:`~models.planners.decompose.DecomposePlanner`). Must be >= 1.
    """

    name: str = "auto"
    large_targets: int = 1000
    workers: int = 1

    def __post_init__(self) -> None:
        if self.large_targets < 1:
            raise ValueError("large_targets must be >= 1.")
        if self.workers < 1:
            raise ValueError("workers must be >= 1.")

    def choose(self, instance: Instance) -> Planner:
        """The planner for ``instance``: ``decompose`` from ``large_targets`` targets on, else ``pyvrp``."""
        if instance.num_targets >= self.large_targets:
            from .decompose import DecomposePlanner

            return DecomposePlanner(workers=self.workers)
        from .pyvrp_planner import PyVRPPlanner

        return PyVRPPlanner()

    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """The chosen planner's plan (labelled ``auto``), within ``time_limit`` seconds."""
        return replace(self.choose(instance).solve(instance, time_limit, seed), planner=self.name)
