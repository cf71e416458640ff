"""Batched inference throughput of the learned router: sub-problems routed per second.

    .venv/bin/python scripts/router_throughput.py [--targets 40] [--count 512] [--threads 2] [--repeats 5]
                                                  [--weights PATH]

Draws ``count`` single-UAV sub-problems of ``targets`` targets from the paper's distribution
(seed 2026), routes them once to warm up, then times ``repeats`` batched greedy calls and as many
POMO-8 calls, and prints the median rate with the slowest and fastest (one call's time varies by
a third on this 2-core machine).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from models.generate import GeneratorConfig, generate_set
from models.neural import Subproblem, load_policy, route_subproblems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=40)
    parser.add_argument("--count", type=int, default=512)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--weights", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    instances = generate_set(GeneratorConfig(num_targets=args.targets, num_uavs=1), args.count)
    subs = [Subproblem(inst, 0, np.arange(args.targets)) for inst in instances]
    policy = load_policy(args.weights, "cpu")
    route_subproblems(subs[:64], policy)  # warm-up
    for pomo in (False, True):
        walls = []
        for _ in range(max(args.repeats, 1)):
            start = time.perf_counter()
            routed = route_subproblems(subs, policy, pomo=pomo, batch_size=args.count)
            walls.append(time.perf_counter() - start)
        rates = args.count / np.array(walls)
        mean = float(np.mean([r.objective(inst.alpha) for r, inst in zip(routed, instances, strict=True)]))
        label = "POMO-8" if pomo else "greedy"
        print(
            f"{label}: {args.count} sub-problems of {args.targets} targets, median {np.median(walls):.2f} s "
            f"= {np.median(rates):.0f}/s (slowest {rates.min():.0f}/s, fastest {rates.max():.0f}/s, "
            f"{len(walls)} calls), mean objective {mean:.3f} ({args.threads} threads)"
        )


if __name__ == "__main__":
    main()
