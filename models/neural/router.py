"""Inference: the trained policy as a :class:`~models.planners.base.Router` and ``BatchRouter``.

:func:`route_subproblems` is the low-level call: many (instance, UAV,
targets) sub-problems at once, possibly of different instances and sizes,
sorted by size and decoded in padded batches, greedy (one rollout) or POMO
(the best of the 8 augmented greedy rollouts, Eq. (28)-(29)), optionally
followed by sampled rollouts within a time budget (not in the paper: an
anytime use of the time a planner is given). Every route is
then rechecked with the instance's own float64 distances and, should rounding
have made it infeasible, repaired by dropping targets (:func:`models.repair.repair_route`).
:class:`TransformerRouter` wraps it in the router interfaces.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from ..planners.base import Deadline
from ..problem import Instance, route_length
from ..repair import repair_route
from .augment import NUM_SYMMETRIES, augment
from .checkpoint import load_weights
from .decode import Greedy, Rollout, Sampling, best_of
from .device import resolve_device
from .features import FIRST_TARGET, Subproblem, build_batch, normalise
from .policy import RoutingPolicy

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
    """``route`` made to meet UAV ``uav``'s capacity and range in real arithmetic: the one repair,
    :func:`models.repair.repair_route` (most length, or load, saved per unit of prize first)."""
    return repair_route(instance, uav, route)


def decode_routes(actions: torch.Tensor, subs: Sequence[Subproblem]) -> list[tuple[int, ...]]:
    """Target indices of each row's route: the node actions (# [batch, steps]) up to the first 0."""
    routes = []
    for nodes, sub in zip(actions.cpu().numpy(), subs, strict=True):
        stop = int(np.argmax(nodes == 0)) if (nodes == 0).any() else len(nodes)
        routes.append(tuple(int(t) for t in sub.targets[nodes[:stop] - FIRST_TARGET]))
    return routes


#: Rows of the first and of the largest sampling round (sub-problems x symmetries x copies); 512
#: rows are about what one batched decode handles at full speed on a CPU.
_FIRST_ROUND_ROWS, _SAMPLE_ROWS = 64, 512
#: The multiple starts' pass costs about this share of one one-start pass per start (it encodes once and
#: decodes ``starts`` times): measured 0.14-0.23 at 16 starts and 0.26-0.38 at 4 (POMO-8, K = 1, N = 40 to
#: K = 10, N = 1000, 1 thread); the deadline check takes 1 + 0.25 x starts one-start passes.
_START_COST = 0.25


def _better(best: Rollout, other: Rollout) -> Rollout:
    """Row by row, ``other`` where its reward is higher (actions padded to a common length)."""
    steps = max(best.actions.shape[1], other.actions.shape[1])
    pad = [torch.nn.functional.pad(r.actions, (0, steps - r.actions.shape[1])) for r in (best, other)]
    take = other.reward > best.reward  # [batch]
    actions = torch.where(take[:, None], pad[1], pad[0])
    return Rollout(actions, *(torch.where(take, o, b) for b, o in zip(best[1:], other[1:], strict=True)))


@torch.inference_mode()
def route_subproblems(
    subs: Sequence[Subproblem],
    policy: RoutingPolicy,
    pomo: bool = False,
    batch_size: int = 512,
    samples: int = 0,
    deadline: Deadline | None = None,
    seed: int = 0,
    starts: int = 1,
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
        Sub-problems per network batch (each is 8 rollouts under ``pomo``), divided by ``starts``.
    samples, deadline, seed
        After the greedy / POMO-8 pass, about ``samples`` sampled rollouts per sub-problem (in
        batched rounds, a multiple of 8: each symmetry alike; seeded by ``seed``) replace a route
        they beat; no round starts that ``deadline`` would not leave time for at the measured
        speed of the last one (None: all rounds run). 0 samples: none.
    starts
        POMO's multiple starts: after the greedy (or POMO-8) pass, every rollout is made again from
        each of the ``starts`` most probable first actions and the best is kept (:func:`.decode.rollout`);
        a batch whose multi-start pass, estimated from its one-start pass, does not fit ``deadline``
        keeps its one-start routes. 1 (default): one start.
    """
    device = next(policy.parameters()).device
    views = NUM_SYMMETRIES if pomo else 1
    routes: list[tuple[int, ...]] = [()] * len(subs)
    generator = torch.Generator(device).manual_seed(seed)
    # 1. Sort by size so that each padded batch holds sub-problems of similar size.
    order = sorted((i for i, s in enumerate(subs) if s.targets.size), key=lambda i: subs[i].targets.size)
    per_batch = max(1, batch_size // starts)  # the same rows per network batch whatever ``starts`` is
    for start in range(0, len(order), per_batch):
        chunk = order[start : start + per_batch]
        # 2. One batched decode (greedy; POMO: the best of the augmented copies), then POMO's multiple
        #    starts where the deadline leaves time for them at that pass's speed (their first start
        #    is the same rollout again, so the result can only improve).
        plain = build_batch([normalise(subs[i]) for i in chunk]).to(device)
        batch = augment(plain, views)
        tic = time.perf_counter()
        result = policy(batch, Greedy())
        if pomo:
            result = best_of(result, views)
        spent = time.perf_counter() - tic
        if starts > 1 and (deadline is None or deadline.left() > (1 + _START_COST * starts) * spent):
            result = _better(result, best_of(policy(batch, Greedy(), starts), views * starts))
        # 3. Optional sampling rounds: each samples every sub-problem under each symmetry ``copies``
        #    times and keeps the best where it beats the route so far. The first round is small;
        #    later ones are sized from the measured time per copy to fit the deadline (at most
        #    _SAMPLE_ROWS rows), and none starts that would not fit.
        left, per_copy, group = samples, 0.0, NUM_SYMMETRIES * len(chunk)
        copies = max(1, _FIRST_ROUND_ROWS // group)
        while left > 0:
            copies = min(copies, -(-left // NUM_SYMMETRIES))
            if deadline is not None and deadline.left() <= per_copy * copies:
                break
            tic = time.perf_counter()
            spread = augment(plain.repeat(copies), NUM_SYMMETRIES)  # row (b copies + c) 8 + a
            result = _better(result, best_of(policy(spread, Sampling(generator)), NUM_SYMMETRIES * copies))
            left -= NUM_SYMMETRIES * copies
            per_copy = (time.perf_counter() - tic) / copies
            copies = max(1, _SAMPLE_ROWS // group)
            if deadline is not None:
                copies = max(1, min(copies, int(0.5 * deadline.left() / max(per_copy, 1e-9))))
        # 4. Node indices -> target indices, then the real-arithmetic check.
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
    samples
        Sampled rollouts per sub-problem after the greedy / POMO-8 pass, kept where they beat it
        (:func:`route_subproblems`); they stop at ``time_limit``. 0 (default): none.
    starts
        POMO's multiple starts: each greedy / POMO-8 rollout is made again from the ``starts`` most
        probable first targets and the best kept, where ``time_limit`` leaves time for it
        (:func:`route_subproblems`). 1 (default): one.

    Notes
    -----
    Without ``samples`` decoding is deterministic, so ``seed`` is unused; ``time_limit`` decides
    only whether the multiple starts and the sampling rounds run (the one-start pass takes
    milliseconds per sub-problem and always runs). With samples the same seed gives the same
    routes when every round fits the time limit.
    """

    name: str = "trans"
    pomo: bool = False
    weights: str | Path | None = None
    device: str = "auto"
    batch_size: int = 512
    num_threads: int = 0
    samples: int = 0
    starts: int = 1

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.num_threads < 0 or self.samples < 0 or self.starts < 1:
            raise ValueError("batch_size and starts must be positive, num_threads and samples >= 0.")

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
        # No time: the one-start greedy / POMO-8 pass only.
        samples, starts = (self.samples, self.starts) if time_limit > 0 else (0, 1)
        deadline = Deadline(time_limit) if samples or starts > 1 else None
        policy = self._policy()
        routed = route_subproblems(subs, policy, self.pomo, self.batch_size, samples, deadline, seed, starts)
        return [r.route for r in routed]
