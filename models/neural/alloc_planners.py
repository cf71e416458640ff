"""The learned hierarchical planners: ``greedy+trans`` and ``mcts+trans`` (Sections 4.2-4.4).

Both allocate with the trained allocator pi_theta and route every UAV's
targets with the trained router pi_phi (POMO-8 by default, Eq. (28)-(29);
one greedy rollout with ``pomo=False``). ``greedy+trans`` takes pi_theta's
greedy allocation; ``mcts+trans`` refines it by :func:`.mcts.search_allocation`.
``insertion+trans`` is their reference without the allocator network: the same
environment (order, candidate slack, mask) with its cheapest-insertion policy.
Every route is rechecked by :func:`~models.planners.base.feasible_routes`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ..planners.base import Deadline, feasible_routes, polish_share, solve_polished
from ..problem import Instance, Plan
from .alloc_env import AllocEnv, build_candidate_batch, insertion_actions
from .alloc_reward import AllocationScorer, routed_objectives
from .allocator import AllocatorPolicy, allocation_rollout, load_allocator
from .decode import Greedy
from .mcts import MCTSConfig, search_allocation
from .policy import RoutingPolicy
from .router import load_policy

__all__ = ["GreedyAllocPlanner", "InsertionAllocPlanner", "MCTSPlanner"]

#: Share of the time limit the search may spend when a final POMO-8 routing follows it (greedy
#: leaf values), when the search's own routes are the plan, and when sampling follows it; and the
#: share by which sampling ends.
_SEARCH_SHARE, _SEARCH_SHARE_ALONE, _SEARCH_SHARE_SAMPLED, _SAMPLING_END = 0.85, 0.92, 0.75, 0.95
#: POMO-8 routing of a sub-problem, in greedy routings of one (8 rollouts, batched): the estimate
#: :class:`MCTSPlanner` checks against the time left before its final POMO-8 routing.
_POMO_COST = 8.0


@dataclass(frozen=True)
class _Learned(ABC):
    name: str = ""
    pomo: bool = True
    allocator_weights: str | Path | None = None
    router_weights: str | Path | None = None
    device: str = "auto"
    num_threads: int = 0
    capacity_slack: bool = True
    range_slack: bool = True
    virtual_agent: bool = True
    polish: float = 0.0

    def __post_init__(self) -> None:
        polish_share(self.polish)

    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan within about ``time_limit`` seconds: the planner's own in ``1 - polish`` of it, then
        (``polish`` > 0) :func:`models.search.polish.polish_plan` in the time left."""
        return solve_polished(self._solve, instance, time_limit, seed, self.polish, self.name)

    @abstractmethod
    def _solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """The planner's own plan within ``time_limit`` seconds."""

    def _router(self) -> RoutingPolicy:
        """The router (after setting torch's threads; raises FileNotFoundError naming a missing file)."""
        if self.num_threads:
            torch.set_num_threads(self.num_threads)
        return load_policy(self.router_weights, self.device)

    def _policies(self) -> tuple[AllocatorPolicy, RoutingPolicy]:
        """Both networks (raises FileNotFoundError naming a missing weights file)."""
        router = self._router()
        return load_allocator(self.allocator_weights, self.device), router

    def _plan(self, instance: Instance, labels: np.ndarray, router: RoutingPolicy, deadline: Deadline) -> Plan:
        _, plans = routed_objectives([instance], [labels], router, self.pomo)
        return Plan(feasible_routes(instance, plans[0]), self.name, deadline.elapsed())


@dataclass(frozen=True)
class GreedyAllocPlanner(_Learned):
    """``greedy+trans``: pi_theta's greedy allocation, then the router.

    Parameters
    ----------
    name, pomo
        Planner label; POMO-8 (True) or greedy (False) final routing.
    allocator_weights, router_weights
        Weights files; ``None``: ``weights/allocator.pt`` and the router's ``DEFAULT_WEIGHTS``.
    device, num_threads
        Torch device (``auto``, ``cpu``, ``cuda``) and intra-op threads (0: leave as is).
    capacity_slack, range_slack
        Hand each UAV candidates beyond its capacity and range when the fleet cannot carry every
        target: the allocator sees the capacities (and ranges) times total demand / total capacity
        (if above 1), and the router picks what each UAV serves (every route is still feasible).
    virtual_agent
        ``False``: the virtual agent only where no UAV is feasible (for an allocator trained so).
    polish
        Share of the time limit kept for :func:`models.search.polish.polish_plan` of the routes (0: the
        networks' own plan); polishing also gets the time the networks leave unused. The registry's
        names polish by default (:data:`models.planners.ALLOCATION_POLISH`, ``MCTS_POLISH``).
    """

    name: str = "greedy+trans"

    @torch.inference_mode()
    def _solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan; deterministic, so ``seed`` is unused."""
        deadline = Deadline(time_limit)
        allocator, router = self._policies()
        if instance.num_targets == 0:
            return Plan.empty(instance, self.name, deadline.elapsed())
        batch = build_candidate_batch([instance], capacity=self.capacity_slack, range_=self.range_slack)
        batch = batch.to(next(allocator.parameters()).device)
        result = allocation_rollout(allocator, batch, Greedy(), virtual_agent=self.virtual_agent)
        return self._plan(instance, AllocEnv(batch).labels(result.state.actions)[0], router, deadline)


@dataclass(frozen=True)
class InsertionAllocPlanner(_Learned):
    """``insertion+trans``: the allocation environment's cheapest-insertion policy, then the router.

    The learned allocator's reference without a network: targets in sweep order, each to the
    feasible UAV whose estimated tour it lengthens least (:func:`.alloc_env.insertion_actions`),
    with the same candidate slack. Fields as :class:`GreedyAllocPlanner` (``allocator_weights``
    is not read).
    """

    name: str = "insertion+trans"

    @torch.inference_mode()
    def _solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan; deterministic, so ``seed`` is unused."""
        deadline = Deadline(time_limit)
        router = self._router()
        if instance.num_targets == 0:
            return Plan.empty(instance, self.name, deadline.elapsed())
        batch = build_candidate_batch([instance], capacity=self.capacity_slack, range_=self.range_slack)
        labels = AllocEnv(batch).labels(insertion_actions(batch, self.virtual_agent))[0]
        return self._plan(instance, labels, router, deadline)


@dataclass(frozen=True)
class MCTSPlanner(_Learned):
    """``mcts+trans``: the allocation refined by MCTS (Section 4.4), then the router.

    Parameters
    ----------
    name, pomo, allocator_weights, router_weights, device, num_threads, capacity_slack, range_slack,
        virtual_agent, polish
        As :class:`GreedyAllocPlanner` (``polish``: the search and its final routing get ``1 - polish``
        of the limit).
    simulations, c_puct, tau, leaf_batch
        Search parameters (:class:`~models.neural.mcts.MCTSConfig`; defaults 80, 1.0, 0, 8).
    value_pomo
        Value leaves by POMO-8 routing, the routing the plan gets (default), instead of the
        router's greedy rollout (``False``: Eq. (31) as the paper writes it). With ``pomo=False``
        leaves and plan are routed greedily.
    samples
        After a POMO-8-valued search (75 % of the limit), sample up to this many more routes per
        UAV of the chosen allocation until 95 % of the limit, keeping those that beat POMO-8
        (:func:`.router.route_subproblems`). 0 (default): none.
    kmeans_candidate
        Before the search, route the allocation of ``kmeans+trans`` (the same K-Means labels for
        the seed) with the search's router, and keep it if it scores higher than the search's
        allocation (default). From about 1,000 targets the search affords only one batch of
        simulations (8 at N = 3000 in 30 s: every leaf is a rollout over all targets and a
        routing of every UAV), so the plan is in effect ``greedy+trans``, and the allocator
        (trained on at most 100 targets) falls below K-Means on some large missions.

    Notes
    -----
    With POMO-8 leaf values the search's best allocation comes with its routes, so the search
    uses 92 % of ``time_limit`` and the plan is those routes. With greedy leaf values
    (``value_pomo=False``) a search that picks by greedy routes keeps allocations the greedy
    rollout happens to flatter: with the slack-trained allocator it ended below ``greedy+trans``
    (docs/benchmarks.md, "MCTS: simulation count and value function"). Then the search uses 85 %
    of the limit and the final plan is routed with POMO-8, unless the time left looks too short
    for it (8 greedy routings per UAV at the search's measured speed): then the plan keeps the
    search's greedy routes, so the limit holds on a slow or busy machine. The same seed gives the
    same plan when the search finishes its simulations before the clock stops it.
    """

    name: str = "mcts+trans"
    simulations: int = 80
    c_puct: float = 1.0
    tau: float = 0.0
    leaf_batch: int = 8
    value_pomo: bool = True
    samples: int = 0
    kmeans_candidate: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        self._config()  # validates
        if self.samples < 0:
            raise ValueError("samples must be >= 0.")

    def _config(self) -> MCTSConfig:
        return MCTSConfig(
            self.simulations, self.c_puct, self.tau, self.leaf_batch,
            capacity_slack=self.capacity_slack, range_slack=self.range_slack, virtual_agent=self.virtual_agent,
        )  # fmt: skip

    def _solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan within about ``time_limit`` seconds."""
        deadline = Deadline(time_limit)
        allocator, router = self._policies()
        if instance.num_targets == 0:
            return Plan.empty(instance, self.name, deadline.elapsed())
        config = self._config()
        final_pomo = self.pomo and not self.value_pomo  # a POMO-8 routing after a greedy-valued search
        sampled = self.samples > 0 and self.pomo and self.value_pomo  # sampling after a POMO-valued search
        share = _SEARCH_SHARE if final_pomo else _SEARCH_SHARE_SAMPLED if sampled else _SEARCH_SHARE_ALONE
        search_deadline = Deadline(max(time_limit * share - deadline.elapsed(), 1e-3))
        scorer = AllocationScorer(instance, router, pomo=self.pomo and self.value_pomo)
        # J and labels of the K-Means allocation, scored as the search scores
        fallback: tuple[float, np.ndarray] | None = None
        if self.kmeans_candidate:
            from ..planners.allocation import KMeansAllocator

            with torch.inference_mode():
                labels = KMeansAllocator().allocate(instance, np.random.default_rng(seed))  # as kmeans+trans
                fallback = (float(scorer.score([labels])[0][0]), labels)
        result = search_allocation(instance, allocator, scorer, config, search_deadline, np.random.default_rng(seed))
        if fallback is not None and fallback[0] > result.value:
            result = replace(result, labels=fallback[1], value=fallback[0])
        uavs = len(np.unique(result.labels[result.labels >= 0]))
        per_route = scorer.seconds / max(scorer.routed, 1)  # one leaf sub-problem, as the search routed it
        if sampled and deadline.left() > (1 - _SAMPLING_END) * time_limit:
            with torch.inference_mode():
                until = Deadline(deadline.left() - (1 - _SAMPLING_END) * time_limit)
                _, plans = routed_objectives(
                    [instance], [result.labels], router, True, samples=self.samples, deadline=until, seed=seed
                )
            return Plan(feasible_routes(instance, plans[0]), self.name, deadline.elapsed())
        if not final_pomo or deadline.left() < _POMO_COST * uavs * per_route:
            # The search's own routes (cached): POMO-8 already, greedy wanted, or no time left for POMO-8.
            with torch.inference_mode():
                _, plans = scorer.score([result.labels])
            return Plan(feasible_routes(instance, plans[0]), self.name, deadline.elapsed())
        with torch.inference_mode():
            return self._plan(instance, result.labels, router, deadline)
