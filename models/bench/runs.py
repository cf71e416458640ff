"""Benchmark runs: every planner on every instance, one :class:`Record` per run.

The records feed the tables of :mod:`models.bench.tables` (the paper's Tables 2-3
and 6-8 for generated sets, gap to best known solution for the Chao TOP
benchmark) and go to CSV as they are.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from ..problem import Instance, evaluate, violations

__all__ = [
    "Record",
    "default_set_name",
    "one_thread_per_worker",
    "read_bks",
    "read_proved",
    "read_records",
    "read_suspect",
    "run",
    "score",
    "warm_up_once",
    "write_csv",
]

if TYPE_CHECKING:  # importing models.planners loads every solver
    from ..planners.base import Planner

PlannerFactory = Callable[[str], "Planner"]

#: Planners already run once in this process (see :func:`warm_up_once`).
_WARMED: set[tuple[PlannerFactory, str]] = set()

_CHAO_NAME = re.compile(r"^(p\d+)\.\d+\.[a-z]+$")
_GENERATED_NAME = re.compile(r"^(.+)-s\d+-\d+$")


@dataclass(frozen=True)
class Record:
    """One planner's result on one instance.

    ``objective``, ``prize``, ``distance``, ``balance``, ``served`` and ``tcr``
    are the terms of J from :func:`models.problem.evaluate` (Eq. (1));
    ``wall_s`` is the wall-clock time of ``solve()`` in seconds, and
    ``time_limit`` the limit it was given. ``feasible`` is true when
    :func:`models.problem.violations` finds nothing. A plan that cannot be
    scored at all (wrong route count, unknown target) has NaN terms.
    """

    set_name: str
    instance: str
    planner: str
    objective: float
    prize: float
    distance: float
    balance: float
    served: int
    num_targets: int
    tcr: float
    wall_s: float
    feasible: bool
    time_limit: float


def default_set_name(instance: Instance) -> str:
    """The set an instance belongs to, read from its name.

    Chao files ``p4.2.j`` belong to set ``p4``; generated instances
    ``uniform-n80-k6-s2026-007`` (see :func:`models.generate.generate_set`)
    to ``uniform-n80-k6``; any other name is its own set.
    """
    for pattern in (_CHAO_NAME, _GENERATED_NAME):
        match = pattern.match(instance.name)
        if match:
            return match.group(1)
    return instance.name


def warm_up_once(factory: PlannerFactory, name: str) -> None:
    """Solve a tiny instance once per planner and process, untimed and discarded.

    Planners import their solvers (OR-Tools, PyVRP) inside ``solve()``; without
    this, the first timed run in each process would pay for the import out of
    its time limit.
    """
    if (factory, name) in _WARMED:
        return
    tiny = Instance(
        depot=np.array([0.5, 0.5]),
        xy=np.array([[0.4, 0.5], [0.6, 0.5], [0.5, 0.4], [0.5, 0.6]]),
        prize=np.array([1.0, 1.0, 1.0, 1.0]),
        demand=np.array([0.1, 0.1, 0.1, 0.1]),
        capacity=np.array([1.0, 1.0]),
        range=np.array([1.0, 1.0]),
        name="warm-up",
    )
    factory(name).solve(tiny, 0.1, 0)
    _WARMED.add((factory, name))


def _solve_one(
    factory: PlannerFactory, name: str, instance: Instance, set_name: str, time_limit: float, seed: int, warm_up: bool
) -> Record:
    """Run one planner on one instance and score the plan (one pool task)."""
    if warm_up:
        warm_up_once(factory, name)
    planner = factory(name)
    start = time.perf_counter()
    plan = planner.solve(instance, time_limit, seed)
    wall_s = time.perf_counter() - start
    return score(instance, plan, set_name, name, wall_s, time_limit)


def score(instance: Instance, plan, set_name: str, planner: str, wall_s: float, time_limit: float) -> Record:
    """The :class:`Record` of ``plan`` on ``instance`` (NaN terms if it cannot be scored at all)."""
    feasible = not violations(instance, plan)
    try:
        ev = evaluate(instance, plan)
        terms = (ev.objective, ev.prize, ev.distance, ev.balance, ev.served, ev.tcr)
    except ValueError:  # the plan cannot even be scored
        terms = (math.nan, math.nan, math.nan, math.nan, 0, 0.0)
    objective, prize, distance, balance, served, tcr = terms
    return Record(
        set_name=set_name,
        instance=instance.name,
        planner=planner,
        objective=float(objective),
        prize=float(prize),
        distance=float(distance),
        balance=float(balance),
        served=int(served),
        num_targets=instance.num_targets,
        tcr=float(tcr),
        wall_s=wall_s,
        feasible=feasible,
        time_limit=float(time_limit),
    )


def one_thread_per_worker() -> None:
    """Pool worker start-up: one BLAS / OpenMP / torch thread per worker, so ``jobs`` workers use ``jobs``
    cores (several multi-threaded torch workers on the same cores slow each other down many times over)."""
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"
    if "torch" in sys.modules:  # inherited from the parent by fork
        sys.modules["torch"].set_num_threads(1)


def run(
    planner_names: Sequence[str],
    instances: Sequence[Instance],
    set_name_of: Callable[[Instance], str] | Mapping[str, str] = default_set_name,
    time_limit: float = 10.0,
    seed: int = 0,
    jobs: int = 1,
    progress: bool = True,
    planner_factory: PlannerFactory | None = None,
    warm_up: bool = True,
) -> list[Record]:
    """Run every planner on every instance.

    Parameters
    ----------
    planner_names
        Registered planner names (see :func:`models.planners.get_planner`).
    instances
        The instances; their names should be unique within a set, since the
        tables pair planners by (set, instance name).
    set_name_of
        The set of each instance: a function of the instance, or a mapping
        from instance name to set name. Default: :func:`default_set_name`.
    time_limit
        Seconds given to each ``solve()`` call.
    seed
        The seed of every ``solve()`` call.
    jobs
        Processes to run in parallel; 1 runs in this process. Each task is
        one (planner, instance) pair. Parallel runs share the CPUs, so their
        wall times are comparable with each other only when ``jobs`` does not
        exceed the free cores; each worker runs one BLAS / torch thread.
    progress
        Show a tqdm progress bar.
    planner_factory
        ``name -> planner``; default :func:`models.planners.get_planner`. Must
        be picklable (a module-level function or class) when ``jobs > 1``.
    warm_up
        Before a planner's first timed run in each process, solve a tiny
        4-target instance once with it (0.1 s limit, untimed, discarded), so
        that solver imports done inside ``solve()`` do not eat the first run's
        time limit.

    Returns
    -------
    list of Record
        Instance-major, in the input order: for each instance, each planner.
        The order does not depend on ``jobs`` or on completion order.
    """
    if not time_limit > 0:
        raise ValueError("time_limit must be positive.")
    if jobs < 1:
        raise ValueError("jobs must be >= 1.")
    if planner_factory is None:
        from ..planners import get_planner  # imports every planner's solver

        planner_factory = get_planner
    if isinstance(set_name_of, Mapping):
        set_names = [set_name_of[instance.name] for instance in instances]
    else:
        set_names = [set_name_of(instance) for instance in instances]
    tasks = [
        (planner_factory, name, instance, set_name, time_limit, seed, warm_up)
        for instance, set_name in zip(instances, set_names, strict=True)
        for name in planner_names
    ]
    bar = tqdm(total=len(tasks), desc="bench", unit="run", disable=not progress)
    results: list[Record | None] = [None] * len(tasks)
    with bar:
        if jobs == 1:
            for index, task in enumerate(tasks):
                results[index] = _solve_one(*task)
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=jobs, initializer=one_thread_per_worker) as pool:
                futures = {pool.submit(_solve_one, *task): index for index, task in enumerate(tasks)}
                for future in as_completed(futures):
                    results[futures[future]] = future.result()
                    bar.update()
    return [record for record in results if record is not None]  # every slot is filled above


# -- files -----------------------------------------------------------------------
def read_bks(path) -> dict[str, float]:
    """Best known prizes from a CSV with columns ``instance,bks`` (more columns are ignored)."""
    with Path(path).open(newline="") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None or not {"instance", "bks"} <= set(reader.fieldnames):
            raise ValueError(f"{path}: expected the columns 'instance' and 'bks'.")
        return {row["instance"]: float(row["bks"]) for row in reader}


def read_suspect(path) -> frozenset[str]:
    """The instances of a CSV with an ``instance`` column (e.g. ``benchmarks/top_chao/suspect.csv``:
    rows of the BKS table whose value is in doubt); an absent file gives none."""
    path = Path(path)
    if not path.exists():
        return frozenset()
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None or "instance" not in reader.fieldnames:
            raise ValueError(f"{path}: expected the column 'instance'.")
        return frozenset(row["instance"] for row in reader)


def read_proved(path) -> dict[str, float]:
    """The ``proved`` column of a CSV with an ``instance`` column (``benchmarks/top_chao/suspect.csv``:
    each row's optimum or proved upper bound, ``uavplan bench bound``); none for an absent file or
    column, or an empty cell."""
    path = Path(path)
    if not path.exists():
        return {}
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None or "proved" not in reader.fieldnames:
            return {}
        try:
            return {row["instance"]: float(row["proved"]) for row in reader if row["proved"].strip()}
        except ValueError as exc:
            raise ValueError(f"{path}: column 'proved': {exc}") from None


def write_csv(rows: Iterable[Mapping | Record], path) -> None:
    """Write rows (dicts or :class:`Record` objects) as CSV.

    The columns are the union of the rows' keys in order of first appearance;
    a row without a column leaves it empty.
    """
    table = [dataclasses.asdict(row) if isinstance(row, Record) else dict(row) for row in rows]
    fields = list(dict.fromkeys(key for row in table for key in row))
    with Path(path).open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(table)


def read_records(path) -> list[Record]:
    """Read back the records written by ``write_csv(records, path)``."""
    types = {field.name: str(field.type) for field in dataclasses.fields(Record)}  # names: future annotations
    convert: dict[str, Callable[[str], Any]] = {"str": str, "float": float, "int": int}
    convert["bool"] = lambda text: text == "True"
    with Path(path).open(newline="") as handle:
        return [Record(**{key: convert[types[key]](row[key]) for key in types}) for row in csv.DictReader(handle)]
