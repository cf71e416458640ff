"""The value of an allocation: route each UAV's targets with the router, score by Eq. (1).

An allocation's value is the objective ``J = prize - alpha * distance -
beta * Psi`` (Eq. (1), :func:`models.problem.evaluate`) of the plan the
router makes from it (Eq. (31): the router's greedy rollout, or POMO-8).
Targets of the virtual agent are unserved, so J is the paper's R_real.
Sub-problems of many allocations (and missions) go through one batched
:func:`.router.route_subproblems` call; an :class:`AllocationScorer` also
caches the route of every (UAV, target set) it has routed, so that MCTS
leaves which share a UAV's targets route them once.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from ..problem import Instance, Plan, evaluate
from .features import Subproblem
from .policy import RoutingPolicy
from .router import route_subproblems

__all__ = ["AllocationScorer", "relaxed", "routed_objectives"]


def relaxed(instance: Instance, lam: float) -> Instance:
    """The instance with every capacity and range multiplied by ``lam`` (Eq. (35)); itself for lam = 1."""
    if lam == 1.0:
        return instance
    return instance.replace(capacity=instance.capacity * lam, range=instance.range * lam)


def _jobs(instance: Instance, labels: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(uav, sorted targets) of every UAV with at least one target."""
    return [(k, np.flatnonzero(labels == k)) for k in range(instance.num_uavs) if (labels == k).any()]


def routed_objectives(
    instances: Sequence[Instance],
    labels: Sequence[np.ndarray],
    policy: RoutingPolicy,
    pomo: bool = False,
    **sampling,
) -> tuple[np.ndarray, list[tuple[tuple[int, ...], ...]]]:
    """J of each mission's routed allocation (one batched routing call) and its routes.

    Parameters
    ----------
    instances, labels
        Missions and their allocations (label -1: the virtual agent).
    policy
        The router.
    pomo
        POMO-8 routing instead of greedy.
    sampling
        ``samples``, ``deadline``, ``seed`` of :func:`.router.route_subproblems` (sampled rollouts
        after the greedy / POMO-8 pass).
    """
    subs, owner = [], []
    for m, (inst, lab) in enumerate(zip(instances, labels, strict=True)):
        for k, targets in _jobs(inst, lab):
            subs.append(Subproblem(inst, k, targets))
            owner.append((m, k))
    routed = route_subproblems(subs, policy, pomo, **sampling) if subs else []
    routes: list[list[tuple[int, ...]]] = [[() for _ in range(inst.num_uavs)] for inst in instances]
    for (m, k), r in zip(owner, routed, strict=True):
        routes[m][k] = r.route
    plans = [tuple(r) for r in routes]
    values = np.array([evaluate(inst, Plan(p)).objective for inst, p in zip(instances, plans, strict=True)])
    return values, plans


class AllocationScorer:
    """Routed value of allocations of one mission, with a route cache per (uav, frozenset(targets)).

    Parameters
    ----------
    instance
        The mission.
    policy
        The router (greedy decoding, Eq. (31), unless ``pomo``).
    pomo
        POMO-8 routing instead of greedy.
    """

    def __init__(self, instance: Instance, policy: RoutingPolicy, pomo: bool = False) -> None:
        self.instance = instance
        self.policy = policy
        self.pomo = pomo
        self.cache: dict[tuple[int, frozenset[int]], tuple[int, ...]] = {}
        self.routed = 0  # sub-problems actually routed (cache misses)
        self.seconds = 0.0  # wall time spent routing them

    def score(self, labels: Sequence[np.ndarray]) -> tuple[np.ndarray, list[tuple[tuple[int, ...], ...]]]:
        """J of each allocation and its routes; only sub-problems not in the cache are routed (one call)."""
        inst = self.instance
        keyed = [[(k, frozenset(t.tolist()), t) for k, t in _jobs(inst, lab)] for lab in labels]
        missing: dict[tuple[int, frozenset[int]], np.ndarray] = {}
        for jobs in keyed:
            for k, key, targets in jobs:
                if (k, key) not in self.cache:
                    missing[(k, key)] = targets
        if missing:
            subs = [Subproblem(inst, k, t) for (k, _), t in missing.items()]
            tic = time.perf_counter()
            for job, r in zip(missing, route_subproblems(subs, self.policy, self.pomo), strict=True):
                self.cache[job] = r.route
            self.seconds += time.perf_counter() - tic
            self.routed += len(missing)
        plans, values = [], []
        for jobs in keyed:
            routes: list[tuple[int, ...]] = [()] * inst.num_uavs
            for k, key, _ in jobs:
                routes[k] = self.cache[(k, key)]
            plans.append(tuple(routes))
            values.append(evaluate(inst, Plan(tuple(routes))).objective)
        return np.array(values), plans
