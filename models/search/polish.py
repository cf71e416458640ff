"""Route polishing: a local search on a plan's routes that never makes it infeasible or worse (issue 16).

:func:`polish_plan` takes a feasible plan (e.g. the learned router's) and

1. **descends**: applies the moves of :mod:`models.search.moves` (2-opt and
   or-opt within routes, insertion of unserved targets that still fit, swaps
   of a served target for an unserved one, removal of targets that cost more
   than they bring), each scored for every UAV at once, until none improves
   the objective J of Eq. (1) (balance term included);
2. **perturbs and descends again** while time is left (an iterated local
   search): a random stretch of one route is removed, its targets are kept
   out while the search refills the route, then let back in; the result is
   the best plan when it scores higher than the best so far, and the next
   starting point when it is within 1 % of the best J (record-to-record
   acceptance), else the search goes on from the previous starting point;
3. **checks** the result as a whole (:func:`models.problem.violations` and
   :func:`models.problem.evaluate`): should it be infeasible or lower than the
   input, the input plan is returned.

On a timed mission (``instance.timing``) every move is also checked in time and J counts the
decayed prizes (:mod:`models.search.moves`), so no step breaks a window or the endurance.

The moves never accept a worse route, so step 1 alone is deterministic; the
perturbations draw from ``numpy.random.default_rng(seed)``, and with
``max_rounds`` they stop after a fixed count (the same plan for the same seed
when the clock does not stop them first).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..problem import Instance, Plan, evaluate, violations
from .moves import EPS, PolishState, insert, or_opt, remove, swap, two_opt

__all__ = ["polish_plan"]

#: At most this share of a route's targets is removed by one perturbation.
_RUIN_SHARE = 0.3
#: Probability that a perturbation may remove up to the whole route instead (a jump to another region).
_BIG_RUIN = 0.2
#: A perturbed plan becomes the next starting point when it is within this share of the best J.
_ACCEPT_SHARE = 0.01


def _descend(state: PolishState, deadline: float) -> None:
    """Apply moves until none improves J or the deadline passes (checked between moves).

    Each round shortens every route (2-opt and or-opt until neither helps), then
    inserts unserved targets while one brings more than it costs, then swaps and
    removes; rounds repeat while a move was made.
    """
    changed = True
    while changed and time.perf_counter() < deadline:
        changed = False
        for move in (two_opt, or_opt, insert, swap, remove):
            while time.perf_counter() < deadline and move(state):
                changed = True


def _perturb(state: PolishState, rng: np.random.Generator) -> np.ndarray:
    """Remove a random stretch of a random non-empty route (1 .. 30 % of its targets, or with
    probability 0.2 up to all of them); returns the removed targets."""
    filled = [k for k, route in enumerate(state.routes) if route]
    k = filled[int(rng.integers(len(filled)))]
    route = state.routes[k]
    share = 1.0 if rng.random() < _BIG_RUIN else _RUIN_SHARE
    size = int(rng.integers(1, max(1, math.ceil(share * len(route))) + 1))
    at = int(rng.integers(len(route) - size + 1))
    removed = np.array(route[at : at + size])
    state.set_route(k, route[:at] + route[at + size :])
    return removed


def polish_plan(
    instance: Instance, plan: Plan, time_limit: float = 0.5, seed: int = 0, max_rounds: int | None = None
) -> Plan:
    """The plan improved by local search and perturbations within ``time_limit``; never infeasible or worse.

    Parameters
    ----------
    instance
        The mission.
    plan
        A feasible plan (one route per UAV; see :func:`models.problem.violations`).
    time_limit
        Seconds for the search (wall clock), > 0; the result keeps ``plan``'s
        planner name and adds the polishing time to its ``wall_s``.
    seed
        Seeds the perturbations.
    max_rounds
        Perturbations at most (0: descend only); ``None``: until the time is up.

    Returns
    -------
    Plan
        The polished plan, or ``plan`` itself when nothing improved it.
    """
    if not time_limit > 0:
        raise ValueError("time_limit must be positive.")
    if max_rounds is not None and max_rounds < 0:
        raise ValueError("max_rounds must be >= 0 (or None).")
    problems = violations(instance, plan)
    if problems:
        raise ValueError(f"polish_plan needs a feasible plan: {problems[0]}.")
    tic = time.perf_counter()
    deadline = tic + time_limit
    rng = np.random.default_rng(seed)
    # 1. Descend from the plan.
    state = PolishState.of(instance, plan.routes)
    _descend(state, deadline)
    best, best_j = state.copy(), state.objective()
    current = best
    # 2. Perturb, descend with the removed targets kept out, then with them let back in; keep the best.
    rounds = 0
    while any(best.routes) and time.perf_counter() < deadline and (max_rounds is None or rounds < max_rounds):
        rounds += 1
        state = current.copy()
        state.tabu = np.zeros(instance.num_targets, dtype=bool)
        state.tabu[_perturb(state, rng)] = True
        _descend(state, deadline)
        state.tabu = np.zeros(0, dtype=bool)
        _descend(state, deadline)
        j = state.objective()
        if j > best_j + EPS:
            best, best_j = state.copy(), j
        if j >= best_j - _ACCEPT_SHARE * abs(best_j):  # record-to-record: go on from a near-best plan
            current = state
    # 3. The whole plan checked once more: feasible and no worse, else the input.
    polished = Plan(tuple(tuple(r) for r in best.routes), plan.planner, plan.wall_s + time.perf_counter() - tic)
    if violations(instance, polished) or evaluate(instance, polished).objective < evaluate(instance, plan).objective:
        return plan
    return polished
