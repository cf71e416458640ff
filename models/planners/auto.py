"""``auto``: the planner that measured best for a mission of this size.

Measured on the development machine (2 cores, 10 s per mission, 5 missions per
size; docs/benchmarks.md, "Large missions"): at N = 300, K = 6 PyVRP on the whole
mission and the decomposition planner (:mod:`models.planners.decompose`) are level
(each ahead on some missions), at N = 500, K = 10 the decomposition is ahead on all
five, and at N = 1000-10000 it is ahead at every size measured, since PyVRP stalls on
large missions. Hence ``large_targets = 500``; below it ``auto`` *is* ``pyvrp``, so it
is exactly at PyVRP's level on the small missions (N = 80-300).
"""

from __future__ import annotations

from collections.abc import Callable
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
    on_progress
        Handed to ``decompose`` (its phase and objective after every round).
    """

    name: str = "auto"
    large_targets: int = 500
    workers: int = 1
    on_progress: Callable[[str, float | None], None] | None = None

    def __post_init__(self) -> None:
        if self.large_targets < 1:
            raise ValueError("large_targets must be >= 1.")
        if self.workers < 1:
            raise ValueError("workers must be >= 1.")

    def choose(self, instance: Instance) -> Planner:
        """The planner for ``instance``: ``decompose`` from ``large_targets`` targets on, else ``pyvrp``."""
        if instance.num_targets >= self.large_targets:
            from .decompose import DecomposePlanner

            return DecomposePlanner(workers=self.workers, on_progress=self.on_progress)
        from .pyvrp_planner import PyVRPPlanner

        return PyVRPPlanner()

    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """The chosen planner's plan (labelled ``auto``), within ``time_limit`` seconds."""
        return replace(self.choose(instance).solve(instance, time_limit, seed), planner=self.name)
