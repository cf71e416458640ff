"""Issue 16's polishing check: the network's K = 1, N = 40 plans polished with what is left of 2 s.

The 20 missions of ``docs/bench/router_k1.md`` (``uavplan generate``'s distribution, seed 2026),
planned by ``kmeans+trans`` (POMO-8) and ``kmeans+trans-greedy`` with a 1 s limit, then improved by
:func:`models.search.polish.polish_plan` until 2 s in all; objective as a share of ``pyvrp``'s with 2 s from
``docs/bench/router_k1_records.csv`` (sum over the missions). Run as ``python -m scripts.polish_k1``.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

from models.generate import GeneratorConfig, generate_set
from models.planners import build_planner
from models.problem import evaluate, violations
from models.search.polish import polish_plan

RECORDS = Path(__file__).resolve().parents[1] / "docs" / "bench" / "router_k1_records.csv"


def main() -> None:
    with RECORDS.open() as f:
        rows = [r for r in csv.DictReader(f) if r["planner"] == "pyvrp" and r["set_name"] == "uniform-n40-k1"]
    reference = {r["instance"]: float(r["objective"]) for r in rows}
    missions = generate_set(GeneratorConfig(num_targets=40, num_uavs=1), 20, 2026)
    base = sum(reference[m.name] for m in missions)
    for name in ("kmeans+trans", "kmeans+trans-greedy"):
        planner, network, polished = build_planner(name, device="cpu"), 0.0, 0.0
        for mission in missions:
            start = time.perf_counter()
            plan = planner.solve(mission, 1.0, 0)
            better = polish_plan(mission, plan, max(2.0 - (time.perf_counter() - start), 0.05), 0)
            if violations(mission, better):
                raise SystemExit(f"{mission.name}: the polished plan is infeasible")
            network += evaluate(mission, plan).objective
            polished += evaluate(mission, better).objective
        print(f"{name}: network {100 * network / base:.1f} % of pyvrp, polished {100 * polished / base:.1f} %")


if __name__ == "__main__":
    main()
