"""The one face of every planner, and the two halves of a hierarchical planner.

Every planner answers ``solve(instance, time_limit, seed) -> Plan``. A
hierarchical planner (the paper's factorial design, Section 5.2) is an
:class:`Allocator` (targets -> UAVs or the virtual agent) followed by a
:class:`Router` (one UAV's targets -> a route) for each UAV.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from ..problem import Instance, Plan
from ..repair import repair_routes
from ..stop import Deadline

__all__ = [
    "VIRTUAL_AGENT",
    "Allocator",
    "BatchRouter",
    "Deadline",
    "Planner",
    "Router",
    "feasible_routes",
    "payload_binds",
]

#: Allocation label of a target given to the virtual agent (rejected).
VIRTUAL_AGENT = -1


def payload_binds(instance: Instance) -> bool:
    """Whether the fleet's payload can bind: the targets' demands add up to more than the UAVs'
    capacities (Eq. (6) summed over the fleet). If not, only the range (Eq. (7)) limits the plan."""
    return bool(instance.demand.sum() > instance.capacity.sum())


@runtime_checkable
class Planner(Protocol):
    """Anything that plans a whole mission."""

    @property
    def name(self) -> str:
        """The planner's registered name (read-only, so frozen dataclasses satisfy the protocol)."""

    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan within ``time_limit`` seconds; the same plan for the same seed
        whenever the search stops on its own work limit rather than the clock."""


class Allocator(Protocol):
    """Assigns every target to a UAV (0..K-1) or to the virtual agent (-1)."""

    @property
    def name(self) -> str:
        """The planner's registered name (read-only, so frozen dataclasses satisfy the protocol)."""

    def allocate(self, instance: Instance, rng: np.random.Generator) -> np.ndarray:
        """Integer labels, shape (N,), each in -1..K-1."""


class Router(Protocol):
    """Routes one UAV over a subset of targets (a prize-collecting single-vehicle problem).

    The router maximises ``prize - alpha * length`` over the targets it visits,
    may leave any of them out, and must return a route that respects UAV
    ``uav``'s capacity and range (with :data:`models.problem.TOLERANCE`).
    """

    @property
    def name(self) -> str:
        """The planner's registered name (read-only, so frozen dataclasses satisfy the protocol)."""

    def route(self, instance: Instance, uav: int, targets: np.ndarray, time_limit: float, seed: int) -> tuple[int, ...]:
        """Target indices (a subset of ``targets``) in visiting order."""


@runtime_checkable
class BatchRouter(Protocol):
    """A router that routes several UAVs of one instance in one call (e.g. one batched network pass)."""

    @property
    def name(self) -> str:
        """The planner's registered name (read-only, so frozen dataclasses satisfy the protocol)."""

    def route_batch(
        self, instance: Instance, jobs: Sequence[tuple[int, np.ndarray]], time_limit: float, seed: int
    ) -> list[tuple[int, ...]]:
        """One route per ``(uav, targets)`` job, in job order, each as :meth:`Router.route` would give."""


#: Share of the time left that polishing may spend, keeping a margin for the checks after it.
_POLISH_SAFETY = 0.9


def polish_share(value: float) -> float:
    """A planner's ``polish`` field checked: the share of its time limit kept for polishing, in [0, 1)."""
    if not 0.0 <= value < 1.0:
        raise ValueError("polish must lie in [0, 1): the share of the time limit kept for polishing.")
    return value


def solve_polished(
    own: Callable[[Instance, float, int], Plan], instance: Instance, time_limit: float, seed: int, share: float,
    name: str,
) -> Plan:  # fmt: skip
    """``own(instance, limit, seed)`` in ``1 - share`` of ``time_limit``, then (``share`` > 0) its routes
    improved by :func:`models.search.polish.polish_plan` in what is left of the whole limit (less a margin): the
    plan labelled ``name`` with the whole wall time, never infeasible or worse than ``own``'s."""
    whole = Deadline(time_limit)
    plan = own(instance, time_limit * (1 - share), seed)
    left = whole.left() * _POLISH_SAFETY
    if share > 0 and left >= 1e-3 and any(plan.routes):
        from ..search.polish import polish_plan

        plan = polish_plan(instance, plan, left, seed)
    return Plan(plan.routes, name, whole.elapsed())


#: The last line of defence behind every planner's "always feasible" promise: the one repair,
#: :func:`models.repair.repair_routes` (a target flown twice is kept on its first route only; a
#: route that breaks its range or capacity loses targets until it fits). Planners should never
#: need it, and tests check they do not.
feasible_routes = repair_routes
