"""Planner registry: every planner by name, all with ``solve(instance, time_limit, seed) -> Plan``.

Names follow the paper's factorial design (Section 5.2): ``<allocation>+<routing>``
with allocation in {random, kmeans} and routing in {alns, ortools, trans, trans-greedy}
(``trans`` is the learned Transformer router of :mod:`models.neural` with POMO-8
inference, ``trans-greedy`` the same network decoding one greedy rollout), plus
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
    """A new planner by name; raises ``KeyError`` with the known names.

    ``NAME:key=value:key=value`` sets fields of a dataclass planner, e.g.
    ``mcts+trans:simulations=40:value_pomo=true`` (for ``<allocation>+<router>``
    planners, fields of the router: ``kmeans+trans:samples=64``); the planner is
    then labelled with the whole string. Unknown fields and bad values raise ``ValueError``.
    """
    base, _, options = name.partition(":")
    try:
        factory = _FACTORIES[base]
    except KeyError:
        raise KeyError(f"unknown planner '{base}' (known: {', '.join(planner_names())})") from None
    planner = factory()
    if not options:
        return planner
    return _with_options(planner, name, options)


def _with_options(planner: Planner, name: str, options: str, shown: str = "") -> Planner:
    """``planner`` with the fields of ``key=value:...`` replaced and its name set to ``name``
    (errors quote ``shown``, default ``name``)."""
    import dataclasses

    if not dataclasses.is_dataclass(planner):
        raise ValueError(f"planner '{name.partition(':')[0]}' takes no options.")
    names = {f.name for f in dataclasses.fields(planner)}
    if "name" not in names and "router" in names and dataclasses.is_dataclass(planner.router):
        # <allocation>+<router> is named after its parts: the options are the router's.
        base, _, text = name.partition(":")
        routing = base.split("+", 1)[1] + ":" + text
        return dataclasses.replace(planner, router=_with_options(planner.router, routing, options, name))
    shown = shown or name
    fields = {f.name: f for f in dataclasses.fields(planner) if f.name != "name" and not f.name.startswith("on_")}
    changes: dict = {"name": name}
    for item in options.split(":"):
        key, sep, text = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"bad planner option '{item}' in '{shown}' (options: {', '.join(sorted(fields))}).")
        current = getattr(planner, key)
        try:
            if isinstance(current, bool):
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                value = text.lower() in ("true", "1")
            elif isinstance(current, int | float):
                value = type(current)(text)
            else:
                value = text
        except ValueError:
            raise ValueError(f"bad value for planner option '{key}' in '{shown}': {text!r}.") from None
        changes[key] = value
    return dataclasses.replace(planner, **changes)


def _hierarchical(allocator: str, router: str) -> Planner:
    """``<allocator>+<router>``: imports only the modules that planner needs."""
    from .hierarchical import AllocateThenRoute

    if allocator == "kmeans":
        from .allocation import KMeansAllocator as allocator_cls
    else:
        from .allocation import RandomAllocator as allocator_cls
    if router == "alns":
        from .alns_router import ALNSRouter as router_cls
    elif router == "ortools":
        from .ortools_router import ORToolsRouter as router_cls
    else:  # the learned router (POMO-8, or greedy): the only branch that imports torch
        from ..neural import TransformerRouter

        return AllocateThenRoute(allocator_cls(), TransformerRouter(name=router, pomo=router == "trans"))
    return AllocateThenRoute(allocator=allocator_cls(), router=router_cls())


def _pyvrp() -> Planner:
    from .pyvrp_planner import PyVRPPlanner

    return PyVRPPlanner()


# Factories import their solver modules when called, so `import models.planners`
# stays light and a planner's import cost is paid before its clock starts.
for _allocator in ("random", "kmeans"):
    for _router in ("alns", "ortools", "trans", "trans-greedy"):
        register(f"{_allocator}+{_router}", lambda a=_allocator, r=_router: _hierarchical(a, r))
register("pyvrp", _pyvrp)


def _learned(allocation: str, pomo: bool, name: str) -> Planner:
    """``greedy+trans`` / ``mcts+trans[-greedy]``: the learned allocator and router (imports torch when called)."""
    from ..neural.alloc_planners import GreedyAllocPlanner, MCTSPlanner

    planner_cls = MCTSPlanner if allocation == "mcts" else GreedyAllocPlanner
    return planner_cls(name=name, pomo=pomo)


def _insertion() -> Planner:
    """``insertion+trans``: the allocation environment's heuristic policy and the learned router."""
    from ..neural.alloc_planners import InsertionAllocPlanner

    return InsertionAllocPlanner()


def _ablation(name: str, weights: str, **options) -> Planner:
    """``mcts+trans`` with an allocator of the ablation (weights in ``weights/``)."""
    from dataclasses import replace
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "weights" / weights
    return replace(_learned("mcts", True, name), allocator_weights=path, **options)


register("greedy+trans", lambda: _learned("greedy", True, "greedy+trans"))
register("insertion+trans", _insertion)
register("mcts+trans-nocurr", lambda: _ablation("mcts+trans-nocurr", "allocator_nocurr.pt"))
register("mcts+trans-nova", lambda: _ablation("mcts+trans-nova", "allocator_nova.pt", virtual_agent=False))
register("mcts+trans", lambda: _learned("mcts", True, "mcts+trans"))
register("mcts+trans-greedy", lambda: _learned("mcts", False, "mcts+trans-greedy"))


def _decompose() -> Planner:
    """``decompose``: PyVRP on groups of neighbouring UAVs until the time limit (large missions)."""
    from .decompose import DecomposePlanner

    return DecomposePlanner()


register("decompose", _decompose)


def _auto() -> Planner:
    """``auto``: ``pyvrp`` for small missions, ``decompose`` for large ones (thresholds in docs/benchmarks.md)."""
    from .auto import AutoPlanner

    return AutoPlanner()


register("auto", _auto)
