"""Planner registry: every planner by name, all with ``solve(instance, time_limit, seed) -> Plan``.

Names follow the paper's factorial design (Section 5.2): ``<allocation>+<routing>``
with allocation in {random, kmeans} and routing in {alns, ortools}, plus
``pyvrp`` (the whole problem solved jointly) as the strong reference. Later
planners (``+trans``, ``mcts+trans``) register here too.
"""

from __future__ import annotations

from collections.abc import Callable

from .base import VIRTUAL_AGENT, Allocator, Deadline, Planner, Router

__all__ = [
    "VIRTUAL_AGENT",
    "Allocator",
    "Deadline",
    "Planner",
    "Router",
    "get_planner",
    "planner_names",
    "register",
]

_FACTORIES: dict[str, Callable[[], Planner]] = {}


def register(name: str, factory: Callable[[], Planner]) -> None:
    """Make ``factory()`` available as planner ``name``."""
    _FACTORIES[name] = factory


def planner_names() -> list[str]:
    """All registered planner names, sorted."""
    return sorted(_FACTORIES)


def get_planner(name: str) -> Planner:
    """A new planner by name; raises ``KeyError`` with the known names."""
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise KeyError(f"unknown planner '{name}' (known: {', '.join(planner_names())})") from None
    return factory()


def _register_classical() -> None:
    from .allocation import KMeansAllocator, RandomAllocator
    from .alns_router import ALNSRouter
    from .hierarchical import AllocateThenRoute
    from .ortools_router import ORToolsRouter
    from .pyvrp_planner import PyVRPPlanner

    allocators = {"random": RandomAllocator, "kmeans": KMeansAllocator}
    routers = {"alns": ALNSRouter, "ortools": ORToolsRouter}
    for a_name, allocator in allocators.items():
        for r_name, router in routers.items():
            register(
                f"{a_name}+{r_name}",
                lambda a=allocator, r=router: AllocateThenRoute(allocator=a(), router=r()),
            )
    register("pyvrp", PyVRPPlanner)


_register_classical()
