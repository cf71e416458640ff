"""The learned hierarchical planners: ``greedy+trans`` and ``mcts+trans`` (Sections 4.2-4.4).

Both allocate with the trained allocator pi_theta and route every UAV's
targets with the trained router pi_phi (POMO-8 by default, Eq. (28)-(29);
one greedy rollout with ``pomo=False``). ``greedy+trans`` takes pi_theta's
greedy allocation; ``mcts+trans`` refines it by :func:`.mcts.search_allocation`.
Every route is rechecked by :func:`~models.planners.base.feasible_routes`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..planners.base import Deadline, feasible_routes
from ..problem import Instance, Plan
from .alloc_env import AllocEnv, build_alloc_batch, candidate_slack
from .alloc_reward import AllocationScorer, routed_objectives
from .allocator import AllocatorPolicy, allocation_rollout, load_allocator
from .decode import Greedy
from .mcts import MCTSConfig, search_allocation
from .policy import RoutingPolicy
from .router import load_policy

__all__ = ["GreedyAllocPlanner", "MCTSPlanner"]

#: Share of the time limit the search may spend; the rest is for the final (POMO) routing.
_SEARCH_SHARE = 0.85
#: POMO-8 routing of a sub-problem, in greedy routings of one (8 rollouts, batched): the estimate
#: :class:`MCTSPlanner` checks against the time left before its final POMO-8 routing.
_POMO_COST = 8.0


@dataclass(frozen=True)
class _Learned:
    name: str = ""
    pomo: bool = True
    allocator_weights: str | Path | None = None
    router_weights: str | Path | None = None
    device: str = "auto"
    num_threads: int = 0
    capacity_slack: bool = True
    virtual_agent: bool = True

    def _policies(self) -> tuple[AllocatorPolicy, RoutingPolicy]:
        """Both networks (raises FileNotFoundError naming a missing weights file)."""
        if self.num_threads:
            torch.set_num_threads(self.num_threads)
        return load_allocator(self.allocator_weights, self.device), load_policy(self.router_weights, self.device)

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
    capacity_slack
        Hand each UAV candidates beyond its capacity when the fleet cannot carry every target:
        the allocator's mask sees the capacities times total demand / total capacity (if above 1),
        and the router picks what each UAV carries (every route is still feasible).
    virtual_agent
        ``False``: the virtual agent only where no UAV is feasible (for an allocator trained so).
    """

    name: str = "greedy+trans"

    @torch.inference_mode()
    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan; deterministic, so ``seed`` is unused."""
        deadline = Deadline(time_limit)
        allocator, router = self._policies()
        if instance.num_targets == 0:
            return Plan.empty(instance, self.name, deadline.elapsed())
        slack = [candidate_slack(instance)] if self.capacity_slack else None
        batch = build_alloc_batch([instance], capacity_slack=slack).to(next(allocator.parameters()).device)
        result = allocation_rollout(allocator, batch, Greedy(), virtual_agent=self.virtual_agent)
        return self._plan(instance, AllocEnv(batch).labels(result.state.actions)[0], router, deadline)


@dataclass(frozen=True)
class MCTSPlanner(_Learned):
    """``mcts+trans``: the allocation refined by MCTS (Section 4.4), then the router.

    Parameters
    ----------
    name, pomo, allocator_weights, router_weights, device, num_threads, capacity_slack, virtual_agent
        As :class:`GreedyAllocPlanner`.
    simulations, c_puct, tau, leaf_batch
        Search parameters (:class:`~models.neural.mcts.MCTSConfig`; defaults 80, 1.0, 0, 8).
    value_pomo
        Value leaves by POMO-8 routing instead of the router's greedy rollout (Eq. (31)).

    Notes
    -----
    The search uses 85 % of ``time_limit``; leaves are routed greedily
    (Eq. (31)) unless ``value_pomo``, the final plan with POMO-8 unless ``pomo=False``
    (or ``value_pomo``: the search's routes are POMO-8 already). When the time left looks
    too short for POMO-8 (8 greedy routings per UAV at the search's measured speed), the
    plan keeps the search's greedy routes, so the limit holds on a slow or busy machine. The same
    seed gives the same plan when the search finishes its simulations before
    the clock stops it.
    """

    name: str = "mcts+trans"
    simulations: int = 80
    c_puct: float = 1.0
    tau: float = 0.0
    leaf_batch: int = 8
    value_pomo: bool = False

    def __post_init__(self) -> None:
        self._config()  # validates

    def _config(self) -> MCTSConfig:
        return MCTSConfig(
            self.simulations, self.c_puct, self.tau, self.leaf_batch,
            capacity_slack=self.capacity_slack, virtual_agent=self.virtual_agent,
        )  # fmt: skip

    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan within about ``time_limit`` seconds."""
        deadline = Deadline(time_limit)
        allocator, router = self._policies()
        if instance.num_targets == 0:
            return Plan.empty(instance, self.name, deadline.elapsed())
        config = self._config()
        search_deadline = Deadline(max(time_limit * _SEARCH_SHARE - deadline.elapsed(), 1e-3))
        scorer = AllocationScorer(instance, router, pomo=self.value_pomo)
        result = search_allocation(instance, allocator, scorer, config, search_deadline, np.random.default_rng(seed))
        uavs = len(np.unique(result.labels[result.labels >= 0]))
        per_route = scorer.seconds / max(scorer.routed, 1)  # one leaf sub-problem, as the search routed it
        if self.value_pomo or not self.pomo or deadline.left() < _POMO_COST * uavs * per_route:
            # The search's own routes (cached): POMO-8 already, greedy wanted, or no time left for POMO-8.
            with torch.inference_mode():
                _, plans = scorer.score([result.labels])
            return Plan(feasible_routes(instance, plans[0]), self.name, deadline.elapsed())
        with torch.inference_mode():
            return self._plan(instance, result.labels, router, deadline)
