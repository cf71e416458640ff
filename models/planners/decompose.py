"""Large missions by decomposition: PyVRP on groups of neighbouring UAVs, round after round.

The planner (:class:`DecomposePlanner`) keeps one feasible plan of the whole
mission and improves it until the time limit (Eq. (1) objective throughout):

1. **Construction** (round 0): the anchors are the barycentres of sweep sectors
   around the depot (:func:`~models.planners.uav_groups.sweep_anchors`); every
   group of UAVs is solved by PyVRP from scratch over the best targets of its cells.
2. **Improvement** (rounds 1, 2, ...): the anchors are the route barycentres;
   the UAVs are grouped anew at random (neighbouring routes together), and each
   group's sub-problem (its routes plus the unserved targets near them) is
   re-solved by PyVRP warm-started from the group's current routes.
3. **Acceptance**: a group's new routes replace its old ones only if the whole
   plan's objective J does not drop (the balance term Psi couples every UAV, so J
   is evaluated over the full plan, :class:`~models.planners.uav_groups.PlanState`);
   the plan is feasible and never worse than before at every moment.
4. **Exchange** (the last ``exchange_share`` of the time): insert and swap moves of
   unserved targets over the whole plan (:func:`~models.planners.exchange.exchange`).
   The fleet's payload binds on large missions, so J is decided by which targets are
   served; a swap of a far target of low prize per demand for a better one that lies
   outside every group's cell (near the depot, say) is a move no group solve makes.
   Measured at N = 3000, K = 40, 30 s of CPU: +0.54 % and +0.51 % on two missions
   over the same rounds without it; run once at the end it beat running it after
   every round (the rounds lost more than it gave) and once halfway as well.

Sub-problem size (``max_targets`` 300, ``min_pool`` 100) and solve length (``iterations`` 150) were
measured on the paper's missions at N = 3000, K = 40, 30 s: J 1154.2 on the mean of five against
1149.8 with 400 / 200 / 300 (more rounds in the same time); where the range binds rather than the
payload (:func:`_payload_spare`) the larger pool and solves (``range_pool``, ``range_iterations``)
stay, as measured on range-bound missions (docs/benchmarks.md, "Smaller sub-problems").

The groups of one round are independent (no shared UAV or target), so they are
solved by ``workers`` processes; their results are offered in group order, so the
plan does not depend on the number of workers. With ``rounds`` set and the clock
not binding, a run is bit-for-bit repeatable for a seed.

Memory: no (N + 2K)^2 matrix is built; PyVRP sees sub-instances of at most
``max_targets`` targets, and unserved targets are assigned to cells with a k-d tree.

On a timed mission (``instance.timing`` set) the sub-instances carry the timing
(:meth:`models.problem.Instance.restrict`), PyVRP plans each with its windows, hover times,
endurance and value tiers (:mod:`models.planners.pyvrp_timing`), the plan state accepts only
routes that keep them and scores the decayed J; the returned plan is checked by the timing rule
once more (:func:`models.repair.repair_routes`, which keeps a feasible plan as it is).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, replace
from multiprocessing import get_context

import numpy as np

from ..problem import Instance, Plan
from ..repair import repair_routes
from .base import Deadline, payload_binds
from .exchange import exchange
from .pyvrp_planner import PyVRPPlanner
from .uav_groups import PlanState, SubProblem, group_uavs, sub_problems, sweep_anchors

__all__ = ["DecomposePlanner"]

#: Seconds kept back at the end for collecting results and shutting the workers down.
_MARGIN_S = 0.1
#: A sub-problem is not started with less than this many seconds left.
_MIN_SOLVE_S = 0.05


@dataclass(frozen=True)
class DecomposePlanner:
    """Decomposition planner for large missions (1,000 targets and more).

    Parameters
    ----------
    name
        Registry name of the planner.
    group_size
        UAVs per sub-problem (neighbouring routes solved jointly). Must be >= 1.
    max_targets
        Most targets in one sub-problem (the group's routed targets always come in).
        Must be >= 1.
    min_pool
        Unserved targets a sub-problem offers its group even when its routes fill
        ``max_targets``. Must be >= 0.
    iterations
        PyVRP iterated-local-search iterations per sub-problem solve (the work limit
        of one solve). Must be >= 1.
    range_pool, range_iterations
        ``min_pool`` and ``iterations`` where the range binds rather than the payload: from the
        construction on when the targets' demands fit the fleet's capacity, else from the first
        improvement round on when the construction's routes use less than ``full_use`` of the
        fleet's payload on the mean (a far cluster, light targets: a UAV serves 50-100 of them,
        and the larger pool and longer solves were measured better there; see the module notes).
    full_use
        Mean capacity use below which the payload is taken not to bind, in (0, 1].
    rounds
        Rounds in all, the first being the construction (so 1 returns the
        construction); 0 means until the time limit.
    workers
        Processes solving a round's sub-problems in parallel; 1 solves them in this
        process. Must be >= 1.
    exchange_share
        Share of the time limit kept for the final exchange phase (step 4), in
        [0, 1); 0 turns it off. With ``rounds`` set, the exchange runs after the last
        round, until it finds no move or the clock stops it.
    on_progress
        Called after every round with its phase (``construction``, ``round 3``) and the
        plan's objective J so far (instance units); None: nobody listens.
    """

    name: str = "decompose"
    group_size: int = 6
    max_targets: int = 300
    min_pool: int = 100
    iterations: int = 150
    range_pool: int = 200
    range_iterations: int = 300
    full_use: float = 0.9
    rounds: int = 0
    workers: int = 1
    exchange_share: float = 0.1
    on_progress: Callable[[str, float | None], None] | None = None

    def __post_init__(self) -> None:
        for field in ("group_size", "max_targets", "iterations", "range_iterations", "workers"):
            if getattr(self, field) < 1:
                raise ValueError(f"{field} must be >= 1.")
        if self.min_pool < 0 or self.range_pool < 0:
            raise ValueError("min_pool and range_pool must be >= 0.")
        if not 0 < self.full_use <= 1:
            raise ValueError("full_use must be in (0, 1].")
        if self.rounds < 0:
            raise ValueError("rounds must be >= 0 (0: until the time limit).")
        if not 0 <= self.exchange_share < 1:
            raise ValueError("exchange_share must be in [0, 1).")

    def solve(self, instance: Instance, time_limit: float, seed: int) -> Plan:
        """A feasible plan within ``time_limit`` seconds; the same plan for a seed when ``rounds`` binds."""
        deadline = Deadline(time_limit)
        state = PlanState(instance, Plan.empty(instance))
        if instance.num_targets == 0:
            return state.plan(self.name, deadline.elapsed())
        end_at = deadline.at - _MARGIN_S
        stop_at = end_at - self.exchange_share * time_limit  # the rounds end here, the exchange at end_at
        anchors = sweep_anchors(instance)
        pool = _pool(self.workers)
        range_binds = not payload_binds(instance)
        try:
            round_ = 0
            while time.perf_counter() < stop_at - _MIN_SOLVE_S and (self.rounds == 0 or round_ < self.rounds):
                # 1. Group neighbouring UAVs (round 0: sweep sectors; then route barycentres).
                rng = np.random.default_rng([seed, round_])
                groups = group_uavs(anchors, self.group_size, rng)
                pool_size, iterations = (
                    (self.range_pool, self.range_iterations) if range_binds else (self.min_pool, self.iterations)
                )
                problems = sub_problems(state, anchors, groups, self.max_targets, pool_size)
                # 2. Solve the independent sub-problems (warm-started from their current routes).
                seeds = rng.integers(0, 2**31, size=len(problems))
                warm = round_ > 0
                stops = _fair_stops(time.perf_counter(), stop_at, len(problems), self.workers)
                tasks = [(p, stop, int(s), iterations, warm) for p, stop, s in zip(problems, stops, seeds, strict=True)]
                results = pool.map(_solve, tasks) if pool is not None else map(_solve, tasks)
                # 3. Accept each group's routes, in group order, where J does not drop.
                for problem, routes in zip(problems, results, strict=True):
                    state.offer(problem.uavs.tolist(), [tuple(problem.targets[list(r)]) for r in routes])
                anchors = state.anchors(anchors)
                if round_ == 0:
                    range_binds = range_binds or _payload_spare(state, self.full_use)
                if self.on_progress is not None:
                    self.on_progress("construction" if round_ == 0 else f"round {round_}", state.objective())
                round_ += 1
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        # 4. Exchange: better unserved targets in place of worse served ones, over the whole plan.
        if self.exchange_share > 0:
            routes = exchange(instance, state.routes, end_at)
            state = PlanState(instance, Plan(routes))
            if self.on_progress is not None:
                self.on_progress("exchange", state.objective())
        if instance.timing is not None:  # the one timing rule is the judge (a no-op on a feasible plan)
            return Plan(repair_routes(instance, state.routes), self.name, deadline.elapsed())
        return state.plan(self.name, deadline.elapsed())


def _payload_spare(state: PlanState, full_use: float) -> bool:
    """Whether the plan's UAVs of finite capacity use less than ``full_use`` of it on the mean."""
    capacity = state.instance.capacity
    finite = np.isfinite(capacity)
    return not finite.any() or float((state.load[finite] / capacity[finite]).mean()) < full_use


def _fair_stops(now: float, stop_at: float, tasks: int, workers: int) -> list[float]:
    """Absolute stop times of a round's ``tasks`` solves: wave w of ``workers`` solves stops at
    ``now + (w + 1) / waves * (stop_at - now)``, so that a slow early solve (a loaded machine, the
    construction's from-scratch solves) cannot take the time of the later ones, which would then
    return their groups' routes unchanged: empty ones in the construction, stranding their targets.
    A solve that ends early leaves its time to the next wave (the stops are absolute)."""
    waves = -(-tasks // workers)
    return [now + (i // workers + 1) / waves * (stop_at - now) for i in range(tasks)]


def _pool(workers: int) -> Executor | None:
    """``workers`` forked processes (one BLAS thread each), or ``None`` for in-process solving."""
    if workers == 1:
        return None
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("fork"), initializer=_one_thread)


def _one_thread() -> None:
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"


def _solve(task: tuple[SubProblem, float, int, int, bool]) -> tuple[tuple[int, ...], ...]:
    """PyVRP on one sub-problem until ``iterations`` or the absolute time ``stop_at``.

    Returns the group's routes in sub-instance indices (its current routes when no
    time is left). ``perf_counter`` is system-wide on Linux, so ``stop_at`` holds
    across processes.
    """
    problem, stop_at, seed, iterations, warm = task
    left = stop_at - time.perf_counter()
    if left < _MIN_SOLVE_S:
        return problem.initial.routes
    planner = replace(PyVRPPlanner(), max_iterations=iterations)
    plan = planner.solve(problem.instance, left, seed, initial=problem.initial if warm else None)
    return plan.routes
