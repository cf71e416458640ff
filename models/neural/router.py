"""Inference: the trained policy as a :class:`~models.planners.base.Router` and ``BatchRouter``.

:func:`route_subproblems` is the low-level call: many (instance, UAV,
targets) sub-problems at once, possibly of different instances and sizes,
sorted by size and decoded in padded batches, greedy (one rollout) or POMO
(the best of the 8 augmented greedy rollouts, Eq. (28)-(29)). Every route is
then rechecked with the instance's own float64 distances and, should rounding
have made it infeasible, trimmed from the end until it is feasible.
:class:`TransformerRouter` wraps it in the router interfaces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from ..problem import TOLERANCE, Instance, route_length
from .augment import NUM_SYMMETRIES, augment
from .checkpoint import load_weights
from .decode import Greedy, best_of
from .features import FIRST_TARGET, Subproblem, build_batch, normalise
from .policy import RoutingPolicy
from .train import resolve_device

__all__ = [
    "DEFAULT_WEIGHTS",
    "RoutedSubproblem",
    "TransformerRouter",
    "decode_routes",
    "load_policy",
    "route_subproblems",
    "trim_route",
]

#: The shipped weights: ``weights/router.pt`` at the repository root.
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[2] / "weights" / "router.pt"


@dataclass(frozen=True)
class RoutedSubproblem:
    """One sub-problem's route and its value in the instance's own units."""

    route: tuple[int, ...]
    prize: float
    length: float

    def objective(self, alpha: float) -> float:
        """prize - alpha * length, the sub-problem's share of Eq. (1)."""
        return self.prize - alpha * self.length


@lru_cache(maxsize=4)
def _cached_policy(path: str, mtime_ns: int, device: str) -> RoutingPolicy:
    return load_weights(path, device)


def load_policy(weights: str | Path | None = None, device: str = "auto") -> RoutingPolicy:
    """The policy in ``weights`` (default :data:`DEFAULT_WEIGHTS`) on ``device``, loaded once per process.

    The cache is keyed by the resolved path and its modification time, so a
    newly exported file is picked up.
    """
    path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if not path.is_file():
        raise FileNotFoundError(f"router weights not found: {path} (train with `uavplan train router`).")
    path = path.resolve()
    return _cached_policy(str(path), path.stat().st_mtime_ns, str(resolve_device(device)))


def trim_route(instance: Instance, uav: int, route: Sequence[int]) -> tuple[int, ...]:
    """The longest prefix of ``route`` that meets UAV ``uav``'s capacity and range in real arithmetic."""
    route = list(route)
    while route and (
        route_length(instance, uav, route) > instance.range[uav] + TOLERANCE
        or instance.demand[route].sum() > instance.capacity[uav] + TOLERANCE
    ):
        route.pop()
    return tuple(route)


def decode_routes(actions: torch.Tensor, subs: Sequence[Subproblem]) -> list[tuple[int, ...]]:
    """Target indices of each row's route: the node actions (# [batch, steps]) up to the first 0."""
    routes = []
    for nodes, sub in zip(actions.cpu().numpy(), subs, strict=True):
        stop = int(np.argmax(nodes == 0)) if (nodes == 0).any() else len(nodes)
        routes.append(tuple(int(t) for t in sub.targets[nodes[:stop] - FIRST_TARGET]))
    return routes


@torch.inference_mode()
def route_subproblems(
    subs: Sequence[Subproblem], policy: RoutingPolicy, pomo: bool = False, batch_size: int = 512
) -> list[RoutedSubproblem]:
    """Route every sub-problem, in input order.

    Parameters
    ----------
    subs
        Sub-problems, of any instances and sizes.
    policy
        The trained policy (:func:`load_policy`); its device is used.
    pomo
        Best of the 8 symmetric greedy rollouts (POMO-8) instead of one greedy rollout.
    batch_size
        Sub-problems per network batch (each is 8 rollouts under ``pomo``).
    """
    device = next(policy.parameters()).device
    views = NUM_SYMMETRIES if pomo else 1
    routes: list[tuple[int, ...]] = [()] * len(subs)
    # 1. Sort by size so that each padded batch holds sub-problems of similar size.
    order = sorted((i for i, s in enumerate(subs) if s.targets.size), key=lambda i: subs[i].targets.size)
    for start in range(0, len(order), batch_size):
        chunk = order[start : start + batch_size]
        # 2. One batched decode (greedy; POMO: the best of the augmented copies).
        batch = augment(build_batch([normalise(subs[i]) for i in chunk]).to(device), views)
        result = policy(batch, Greedy())
        if pomo:
            result = best_of(result, views)
        # 3. Node indices -> target indices, then the real-arithmetic check.
        for i, route in zip(chunk, decode_routes(result.actions, [subs[i] for i in chunk]), strict=True):
            routes[i] = trim_route(subs[i].instance, subs[i].uav, route)
    return [
        RoutedSubproblem(r, float(s.instance.prize[list(r)].sum()), route_length(s.instance, s.uav, r))
        for r, s in zip(routes, subs, strict=True)
    ]


@dataclass(frozen=True)
class TransformerRouter:
    """The learned router (Section 4.3): greedy, or POMO-8 with ``pomo=True``.

    Parameters
    ----------
    name
        Label in planner names (``kmeans+trans``).
    pomo
        Best of the 8 augmented greedy rollouts instead of one greedy rollout.
    weights
        Weights file; ``None`` means :data:`DEFAULT_WEIGHTS`.
    device
        ``auto`` (CUDA when available), ``cpu`` or ``cuda``.
    batch_size
        Sub-problems per network batch.
    num_threads
        Set torch's intra-op threads before routing; 0 leaves them as they are.

    Notes
    -----
    Decoding is deterministic, so ``seed`` is unused; ``time_limit`` is not
    enforced either (one greedy pass takes milliseconds per sub-problem).
    """

    name: str = "trans"
    pomo: bool = False
    weights: str | Path | None = None
    device: str = "auto"
    batch_size: int = 512
    num_threads: int = 0

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.num_threads < 0:
            raise ValueError("batch_size must be positive and num_threads >= 0.")

    def _policy(self) -> RoutingPolicy:
        if self.num_threads:
            torch.set_num_threads(self.num_threads)
        return load_policy(self.weights, self.device)

    def route(self, instance: Instance, uav: int, targets: np.ndarray, time_limit: float, seed: int) -> tuple[int, ...]:
        """A feasible route over a subset of ``targets`` (see :class:`~models.planners.base.Router`)."""
        return self.route_batch(instance, [(uav, targets)], time_limit, seed)[0]

    def route_batch(
        self, instance: Instance, jobs: Sequence[tuple[int, np.ndarray]], time_limit: float, seed: int
    ) -> list[tuple[int, ...]]:
        """One route per ``(uav, targets)`` job, in job order, from one batched pass."""
        subs = [Subproblem(instance, uav, np.unique(np.asarray(t, dtype=np.int64))) for uav, t in jobs]
        return [r.route for r in route_subproblems(subs, self._policy(), self.pomo, self.batch_size)]
