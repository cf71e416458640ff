"""Planner registry: every planner by name, all with ``solve(instance, time_limit, seed) -> Plan``.

Names follow the paper's factorial design (Section 5.2): ``<allocation>+<routing>``
with allocation in {random, kmeans} and routing in {alns, ortools, trans, trans-greedy}
(``trans`` is the learned Transformer router of :mod:`models.neural` with POMO-8
inference from :data:`ROUTER_STARTS` first targets, ``trans-greedy`` the same network
decoding one greedy rollout), plus
``pyvrp`` (the whole problem solved jointly) as the strong reference, the learned
allocators (``greedy+trans``, ``mcts+trans``), the large-mission planners and baselines.

This module is the one place that turns a planner name into a planner. Each planner is a
:class:`PlannerSpec`: how to build it from the learned models at hand (:class:`LearnedModels`),
which learned models it needs and the planner that runs instead when one is missing
(``fallback``), whether the service offers it (``served``) and whether it plans on the
instance's distances (``reads_dist``). Callers ask :func:`build_planner`, :func:`resolve`,
:func:`planner_spec` and :func:`served_planners`; they never take a name apart themselves.
Adding a planner is its own module plus one :func:`register` call below.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from .base import VIRTUAL_AGENT, Allocator, Deadline, Planner, Router

__all__ = [
    "ALLOCATION_POLISH",
    "MCTS_POLISH",
    "ROUTER_STARTS",
    "VIRTUAL_AGENT",
    "Allocator",
    "Deadline",
    "LearnedModels",
    "ModelKind",
    "Planner",
    "PlannerSpec",
    "Router",
    "build_planner",
    "get_planner",
    "planner_names",
    "planner_spec",
    "register",
    "resolve",
    "served_planners",
]

#: The kinds of learned model a planner may need (the service keeps one active version of each).
ModelKind = Literal["router", "allocator"]
_KINDS = ("router", "allocator")
_WEIGHTS = Path(__file__).resolve().parents[2] / "weights"


@dataclass(frozen=True)
class LearnedModels:
    """The weights files a planner is built with (None: the planner's shipped default) and the
    torch device of the learned planners (``auto``: CUDA when available)."""

    router: str | Path | None = None
    allocator: str | Path | None = None
    device: str = "auto"


@dataclass(frozen=True)
class PlannerSpec:
    """One registered planner.

    Parameters
    ----------
    name
        Registry name (no ``:``; options follow it as ``NAME:key=value``).
    build
        ``build(models)``: a new planner labelled ``name``, with the weights of ``models`` for
        the kinds it ``needs`` (an import of its solver happens here, not at registration).
    needs
        The learned models it plans with, the one a mission records (``model_version_id``)
        first: ``("allocator", "router")`` for the learned allocators, ``("router",)`` for the
        learned router.
    fallback
        The planner that runs instead when a model of ``needs`` is missing (its own fallback
        applies in turn); None: none (the planner needs its models).
    served
        Whether the service offers it (False: research ablations tied to their own weights, and
        references).
    reads_dist
        Whether it plans on ``instance.dist`` (so it flies around no-fly zones given as
        ``Instance.dist_matrix``); False: it reads the coordinates (straight lines), as the
        learned planners do, and its routes are repaired on the real distances afterwards.
    honours_time
        Whether it plans with ``instance.timing`` (windows, hover times, endurance, wind and the
        decaying value, :mod:`models.timing`); False: it plans as if time did not exist and its
        routes are repaired by the timing rule afterwards (:func:`models.repair.repair_routes`
        drops the targets a window or the endurance cannot keep), and the service says so.
    """

    name: str
    build: Callable[[LearnedModels], Planner]
    needs: tuple[ModelKind, ...] = ()
    fallback: str | None = None
    served: bool = True
    reads_dist: bool = True
    honours_time: bool = False

    def __post_init__(self) -> None:
        if not self.name or ":" in self.name:
            raise ValueError(f"planner name must be non-empty and without ':', got {self.name!r}.")
        if unknown := [kind for kind in self.needs if kind not in _KINDS]:
            raise ValueError(f"planner '{self.name}' needs unknown model kinds {unknown} (kinds: {_KINDS}).")
        if self.fallback == self.name:
            raise ValueError(f"planner '{self.name}' cannot fall back to itself.")


_SPECS: dict[str, PlannerSpec] = {}


def register(spec: PlannerSpec) -> None:
    """Make ``spec`` available by its name; a name registered twice is a ValueError."""
    if spec.name in _SPECS:
        raise ValueError(f"planner '{spec.name}' is registered already.")
    _SPECS[spec.name] = spec


def planner_names() -> list[str]:
    """All registered planner names, sorted."""
    return sorted(_SPECS)


def served_planners() -> list[str]:
    """The planner names the service offers (``served``), sorted."""
    return [name for name in planner_names() if _SPECS[name].served]


def planner_spec(name: str) -> PlannerSpec:
    """The spec of planner ``name`` (options after ``:`` allowed); ``KeyError`` with the known names."""
    base = name.partition(":")[0]
    try:
        return _SPECS[base]
    except KeyError:
        raise KeyError(f"unknown planner '{base}' (known: {', '.join(planner_names())})") from None


def resolve(name: str, available: Collection[str]) -> str:
    """The planner that runs when ``name`` is asked for and the learned models of the kinds in
    ``available`` are at hand: ``name`` itself when it has every model it needs, else its
    ``fallback``, resolved in turn (options are kept only on ``name`` itself).

    Raises ``KeyError`` for an unknown name and ``ValueError`` when a needed model is missing
    and there is no fallback.
    """
    spec = planner_spec(name)
    seen = [spec.name]
    while missing := [kind for kind in spec.needs if kind not in available]:
        if spec.fallback is None:
            raise ValueError(f"planner '{spec.name}' needs a {missing[0]} model and has no fallback.")
        spec = planner_spec(spec.fallback)
        if spec.name in seen:
            raise ValueError(f"planner fallbacks loop: {' -> '.join([*seen, spec.name])}.")
        seen.append(spec.name)
    return name if len(seen) == 1 else spec.name


def build_planner(
    name: str,
    *,
    router_weights: str | Path | None = None,
    allocator_weights: str | Path | None = None,
    device: str = "auto",
    on_progress: Callable[[str, float | None], None] | None = None,
) -> Planner:
    """A new planner by name; raises ``KeyError`` with the known names.

    ``router_weights`` and ``allocator_weights`` are the weights files of the learned models
    (None: the shipped defaults), read only by planners that need that kind; ``device`` is the
    learned planners' torch device. ``on_progress(phase, best_objective)`` is handed to the
    planners that report progress (a dataclass field ``on_progress``).

    ``NAME:key=value:key=value`` sets fields of a dataclass planner, e.g.
    ``mcts+trans:simulations=40:value_pomo=true`` (for ``<allocation>+<router>``
    planners, fields of the router: ``kmeans+trans:samples=64``); the planner is
    then labelled with the whole string. Unknown fields and bad values raise ``ValueError``.
    """
    spec = planner_spec(name)
    planner = spec.build(LearnedModels(router_weights, allocator_weights, device))
    options = name.partition(":")[2]
    if options:
        planner = _with_options(planner, name, options)
    if on_progress is not None and "on_progress" in _fields(planner):
        planner = dataclasses.replace(planner, on_progress=on_progress)  # type: ignore[type-var]
    return planner


def get_planner(name: str) -> Planner:
    """:func:`build_planner` with the shipped weights on the default device."""
    return build_planner(name)


def _is_dataclass_object(value: object) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def _fields(planner: Any) -> set[str]:
    return {f.name for f in dataclasses.fields(planner)} if _is_dataclass_object(planner) else set()


def _with_options(planner: Any, name: str, options: str, shown: str = "") -> Any:
    """``planner`` with the fields of ``key=value:...`` replaced and its name set to ``name``
    (errors quote ``shown``, default ``name``)."""
    if not _is_dataclass_object(planner):
        raise ValueError(f"planner '{name.partition(':')[0]}' takes no options.")
    names = _fields(planner)
    if "label" in names and "router" in names and _is_dataclass_object(planner.router):
        # <allocation>+<router>: its own options (polish) and the router's; labelled with the whole name.
        own_fields = names - {"allocator", "router", "label"}
        items = options.split(":")
        own = [item for item in items if item.partition("=")[0] in own_fields]
        known = own_fields | _fields(planner.router) - {"name"}
        for item in items:
            if "=" not in item or item.partition("=")[0] not in known:
                raise ValueError(f"bad planner option '{item}' in '{name}' (options: {', '.join(sorted(known))}).")
        rest = ":".join(item for item in items if item not in own)
        if rest:
            routing = f"{planner.router.name}:{rest}"
            planner = dataclasses.replace(planner, router=_with_options(planner.router, routing, rest, name))
        return dataclasses.replace(planner, label=name, **_changes(planner, own, own_fields, name))
    fields = names - {"name"}
    return dataclasses.replace(planner, name=name, **_changes(planner, options.split(":"), fields, shown or name))


def _changes(planner: Any, items: list[str], fields: set[str], shown: str) -> dict:
    """The field values of the ``key=value`` ``items`` (each key one of ``fields``), typed as the current ones."""
    fields = {f for f in fields if not f.startswith("on_")}
    # Declared types (strings under postponed annotations): "None" lets an option be unset, and a
    # field whose value is None now is typed by its declaration.
    declared = {f.name: str(f.type) for f in dataclasses.fields(planner)}
    changes: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"bad planner option '{item}' in '{shown}' (options: {', '.join(sorted(fields))}).")
        current = getattr(planner, key)
        kind = declared.get(key, "")
        value: object
        if "None" in kind and text.lower() == "none":
            changes[key] = None
            continue
        if current is None:
            current = 0.0 if "float" in kind else 0 if "int" in kind else ""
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
    return changes


# -- the planners ------------------------------------------------------------------------------
# Builders import their solver modules when called, so `import models.planners` stays light and
# a planner's import cost is paid before its clock starts. Only the learned ones import torch.


def _kmeans() -> Allocator:
    from .allocation import KMeansAllocator

    return KMeansAllocator()


def _random() -> Allocator:
    from .allocation import RandomAllocator

    return RandomAllocator()


def _alns(models: LearnedModels) -> Router:
    from .alns_router import ALNSRouter

    return ALNSRouter()


def _ortools(models: LearnedModels) -> Router:
    from .ortools_router import ORToolsRouter

    return ORToolsRouter()


#: POMO's multiple starts of the ``trans`` router (POMO-8 from each of the 16 most probable first targets):
#: K = 1, N = 40 96.6 % of PyVRP against 93.0 % with one start; 8 starts 95.8 %, 32 no more than 16
#: (docs/bench/router.md, "Multiple starts"). ``trans-greedy`` stays one greedy rollout.
ROUTER_STARTS = 16


def _trans(pomo: bool) -> Callable[[LearnedModels], Router]:
    """The learned router (POMO-8 from :data:`ROUTER_STARTS` first targets, or one greedy rollout) with the
    router weights of ``models``."""

    def build(models: LearnedModels) -> Router:
        from ..neural import TransformerRouter

        name = "trans" if pomo else "trans-greedy"
        starts = ROUTER_STARTS if pomo else 1
        return TransformerRouter(name=name, pomo=pomo, weights=models.router, device=models.device, starts=starts)

    return build


@dataclass(frozen=True)
class _Routing:
    """A router of the factorial design: how to build it, the learned models it needs, the classical
    router its planners fall back on without them, whether it reads ``instance.dist`` and whether it
    plans with ``instance.timing``."""

    build: Callable[[LearnedModels], Router]
    needs: tuple[ModelKind, ...] = ()
    fallback: str | None = None
    reads_dist: bool = True
    honours_time: bool = False


_ROUTERS = {
    "alns": _Routing(_alns, honours_time=True),
    "ortools": _Routing(_ortools, honours_time=True),
    "trans": _Routing(_trans(pomo=True), ("router",), "ortools", reads_dist=False),
    "trans-greedy": _Routing(_trans(pomo=False), ("router",), "ortools", reads_dist=False),
}


def _hierarchical(allocator: Callable[[], Allocator], router: Callable[[LearnedModels], Router]):
    def build(models: LearnedModels) -> Planner:
        from .hierarchical import AllocateThenRoute

        return AllocateThenRoute(allocator=allocator(), router=router(models))

    return build


for _allocation, _allocator in (("random", _random), ("kmeans", _kmeans)):
    for _name, _routing in _ROUTERS.items():
        register(
            PlannerSpec(
                f"{_allocation}+{_name}",
                _hierarchical(_allocator, _routing.build),
                needs=_routing.needs,
                fallback=f"{_allocation}+{_routing.fallback}" if _routing.fallback else None,
                reads_dist=_routing.reads_dist,
                honours_time=_routing.honours_time,
            )
        )


def _pyvrp(models: LearnedModels) -> Planner:
    from .pyvrp_planner import PyVRPPlanner

    return PyVRPPlanner()


register(PlannerSpec("pyvrp", _pyvrp, honours_time=True))


def _alloc_planners():
    """:mod:`models.neural.alloc_planners` (imports torch)."""
    from ..neural import alloc_planners

    return alloc_planners


def _learned(planner_cls: Callable[[], type], name: str, pomo: bool, allocator: str = "", **options):
    """A learned-allocation planner (``planner_cls()``: its class) with the router and allocator of
    ``models``; ``allocator``: its own weights file in ``weights/`` instead (the ablations)."""

    def build(models: LearnedModels) -> Planner:
        return planner_cls()(
            name=name,
            pomo=pomo,
            allocator_weights=_WEIGHTS / allocator if allocator else models.allocator,
            router_weights=models.router,
            device=models.device,
            **options,
        )

    return build


def _mcts() -> type:
    return _alloc_planners().MCTSPlanner


def _greedy_alloc() -> type:
    return _alloc_planners().GreedyAllocPlanner


def _insertion_alloc() -> type:
    return _alloc_planners().InsertionAllocPlanner


def _allocating(name: str, planner_cls: Callable[[], type], pomo: bool, fallback: str, **options) -> PlannerSpec:
    """``greedy+trans`` / ``mcts+trans[-greedy]``: the learned allocator and router; without either,
    ``fallback``."""
    build = _learned(planner_cls, name, pomo, **options)
    return PlannerSpec(name, build, needs=("allocator", "router"), fallback=fallback, reads_dist=False)


def _reference(name: str, build: Callable[[LearnedModels], Planner]) -> PlannerSpec:
    """A research planner the service does not run: the learned router with an allocator of its own."""
    return PlannerSpec(name, build, needs=("router",), served=False, reads_dist=False)


#: Default ``polish`` shares of the learned-allocation planners (docs/benchmarks.md, "Polishing the learned
#: planners' routes": ahead of the plain form on all 40 missions at N = 80-300). MCTS spends most of its
#: limit searching; the one-shot planners leave nearly all of it to polishing anyway. ``<allocation>+<router>``
#: (``kmeans+trans``, ``random+trans``) stays the networks' own decoding, so that it measures the network.
MCTS_POLISH = 0.3
ALLOCATION_POLISH = 0.5

register(_allocating("greedy+trans", _greedy_alloc, True, "kmeans+trans", polish=ALLOCATION_POLISH))
register(_allocating("mcts+trans", _mcts, True, "kmeans+trans", polish=MCTS_POLISH))
register(_allocating("mcts+trans-greedy", _mcts, False, "kmeans+trans-greedy", polish=MCTS_POLISH))
# The learned allocator's heuristic reference, and the ablations tied to their own allocator weights.
register(_reference("insertion+trans", _learned(_insertion_alloc, "insertion+trans", True, polish=ALLOCATION_POLISH)))
_nocurr = _learned(_mcts, "mcts+trans-nocurr", True, "allocator_nocurr.pt", polish=MCTS_POLISH)
register(_reference("mcts+trans-nocurr", _nocurr))
_nova = _learned(_mcts, "mcts+trans-nova", True, "allocator_nova.pt", virtual_agent=False, polish=MCTS_POLISH)
register(_reference("mcts+trans-nova", _nova))


def _decompose(models: LearnedModels) -> Planner:
    """``decompose``: PyVRP on groups of neighbouring UAVs until the time limit (large missions)."""
    from .decompose import DecomposePlanner

    return DecomposePlanner()


def _auto(models: LearnedModels) -> Planner:
    """``auto``: insertion then ``pyvrp`` (warm-started again after a collapse) for small missions,
    ``decompose`` (or ``pyvrp`` when the range binds) for large ones (:mod:`models.planners.auto`;
    measurements in docs/benchmarks.md)."""
    from .auto import AutoPlanner

    return AutoPlanner()


register(PlannerSpec("decompose", _decompose, honours_time=True))
register(PlannerSpec("auto", _auto, honours_time=True))


def _cheapest_insertion(models: LearnedModels) -> Planner:
    """``insertion``: greedy cheapest insertion by the gain in J, no solver (a fast baseline)."""
    from .insertion import CheapestInsertionPlanner

    return CheapestInsertionPlanner()


register(PlannerSpec("insertion", _cheapest_insertion, honours_time=True))
