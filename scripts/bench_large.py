"""Large-mission benchmark: planners on generated missions with the depot at a random point.

``uavplan bench`` puts the depot at the centre of the square; the large-mission
issue measures missions of the paper's distribution (Section 5.1) whose depot is
drawn uniformly in the unit square (``default_rng([seed, n, k, index, 7])``).
Each run is one fresh forked process, so its peak resident memory (``ru_maxrss``
of the planner process, and of its largest worker process) is the run's own; the
plan is scored in this process by :func:`models.problem.evaluate` and checked by
:func:`models.problem.violations`. Runs one at a time (the comparison is at equal
wall time; wrap the call in ``flock /tmp/uavplan-cpu.lock``)::

    python scripts/bench_large.py --sizes 1000:20 --count 5 --planners pyvrp,decompose \
        --time-limit 10 --pairs decompose:pyvrp --out docs/bench/large_n1000_10s

writes ``<out>.md`` (the table of :func:`models.tables.factorial_table` plus peak
memory) and ``<out>_records.csv``.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from models.bench import Record, score, write_csv
from models.generate import PAPER_SEED, GeneratorConfig, generate_set
from models.problem import Instance
from models.tables import factorial_table


def missions(n: int, k: int, count: int, seed: int) -> list[Instance]:
    """``generate_set`` missions with the depot (every UAV's base) moved to a random point."""
    out = []
    for index, instance in enumerate(generate_set(GeneratorConfig(num_targets=n, num_uavs=k), count, seed)):
        depot = np.random.default_rng([seed, n, k, index, 7]).uniform(0.0, 1.0, size=2)
        out.append(instance.replace(depot=depot, start=None, end=None))
    return out


def _run(name: str, instance: Instance, time_limit: float, seed: int) -> tuple:
    """One timed solve in this (fresh) process: routes, wall seconds, peak RSS of self and children (MiB)."""
    from models.planners import get_planner

    planner = get_planner(name)
    planner.solve(missions(12, 2, 1, 0)[0], 0.1, 0)  # warm-up: imports paid before the clock starts
    start = time.perf_counter()
    plan = planner.solve(instance, time_limit, seed)
    wall_s = time.perf_counter() - start
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return plan, wall_s, own, children


def measure(name: str, instance: Instance, time_limit: float, seed: int) -> tuple[Record, float, float]:
    """Solve in a fresh forked process, then score in this one (on a copy, so no matrix stays cached)."""
    with ProcessPoolExecutor(max_workers=1, mp_context=get_context("fork")) as pool:
        plan, wall_s, own, children = pool.submit(_run, name, instance, time_limit, seed).result()
    scored = instance.replace()
    record = score(scored, plan, f"n{instance.num_targets}-k{instance.num_uavs}", name, wall_s, time_limit)
    return record, own, children


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", required=True, help="N:K,N:K")
    parser.add_argument("--count", type=int, default=5)
    parser.add_argument("--planners", required=True, help="names, NAME@SECONDS for an own limit")
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=PAPER_SEED)
    parser.add_argument("--pairs", default="", help="A:B,C:D (Wilcoxon); B has no options")
    parser.add_argument("--out", required=True, help="path prefix of <out>.md and <out>_records.csv")
    args = parser.parse_args()
    records, memory = [], {}
    for size in args.sizes.split(","):
        n, k = (int(v) for v in size.split(":"))
        for instance in missions(n, k, args.count, args.seed):
            for entry in args.planners.split(","):
                name, _, limit = entry.partition("@")
                record, own, children = measure(name, instance, float(limit or args.time_limit), args.seed)
                records.append(dataclasses.replace(record, planner=entry))
                memory.setdefault((record.set_name, entry), []).append((own, children))
                print(
                    f"{instance.name} {entry}: J = {record.objective:.2f} in {record.wall_s:.2f} s, "
                    f"feasible {record.feasible}, peak {own:.0f} MiB (+ worker {children:.0f} MiB)",
                    flush=True,
                )
                write_csv(records, f"{args.out}_records.csv")
    pairs = [tuple(p.rsplit(":", 1)) for p in args.pairs.split(",") if p]  # A may hold options
    markdown, _ = factorial_table(records, pairs)
    lines = [
        "| Set | Method | Peak RSS, planner process (MiB) | Peak RSS, largest worker (MiB) |",
        "| :--- | :--- | ---: | ---: |",
    ]
    for (set_name, entry), values in memory.items():
        own, children = np.array(values).max(axis=0)
        lines.append(f"| {set_name} | {entry} | {own:.0f} | {children:.0f} |")
    with open(f"{args.out}.md", "w") as handle:
        handle.write(markdown + "\n### Peak memory (max over missions)\n\n" + "\n".join(lines) + "\n")
    print(markdown)


if __name__ == "__main__":
    main()
