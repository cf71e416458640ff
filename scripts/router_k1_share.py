"""A router's share of the recorded PyVRP objectives on the K = 1 benchmark missions, without rerunning PyVRP.

    python -m scripts.router_k1_share [--weights PATH] [--records docs/bench/router_k1_records.csv]

Routes the 20 single-UAV missions per size of ``scripts/bench_learned.sh k1`` (N = 20 / 40 / 60,
seed 2026) greedily and by POMO-8 and divides the mean objective by the mean PyVRP objective the
records hold: a quick check of a checkpoint before the full benchmark (the shares of the bench
tables are the same ratio of means).
"""

from __future__ import annotations

import argparse
import csv

import numpy as np
import torch

from models.generate import GeneratorConfig, generate_set
from models.neural import Subproblem, load_policy, route_subproblems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="router weights (default weights/router.pt)")
    parser.add_argument("--records", default="docs/bench/router_k1_records.csv")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--starts", type=int, default=1, help="POMO's multiple starts per rollout (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    policy = load_policy(args.weights)
    with open(args.records, newline="") as handle:
        reference = {r["instance"]: float(r["objective"]) for r in csv.DictReader(handle) if r["planner"] == "pyvrp"}
    for n in (20, 40, 60):
        missions = generate_set(GeneratorConfig(num_targets=n, num_uavs=1), 20, 2026)
        subs = [Subproblem(m, 0, np.arange(n)) for m in missions]
        pyvrp = np.mean([reference[m.name] for m in missions])
        shares = []
        for pomo in (False, True):
            routed = route_subproblems(subs, policy, pomo=pomo, starts=args.starts)
            shares.append(100 * np.mean([r.objective(m.alpha) for m, r in zip(missions, routed, strict=True)]) / pyvrp)
        print(f"N = {n}: greedy {shares[0]:.1f} %, POMO-8 {shares[1]:.1f} % of PyVRP's recorded objective")


if __name__ == "__main__":
    main()
