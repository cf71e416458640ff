"""Compare target orders of the allocation environment with a cheapest-insertion policy (no learning).

    python -m scripts.allocation_order --sizes 80,200,300 --count 5

For each order the policy gives every target, in that order, to the feasible UAV with the cheapest
insertion into its estimated tour (the virtual agent when none is feasible); the router's greedy
rollout routes the result. Prints the mean objective J (Eq. 1) and the virtual-agent share per order,
beside `kmeans+trans-greedy`. This is the measurement behind the sweep order of
models/neural/alloc_env.py.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from models.generate import GeneratorConfig, generate_set
from models.neural import alloc_env
from models.neural.alloc_env import AllocEnv, build_alloc_batch, insertion_actions
from models.neural.alloc_reward import routed_objectives
from models.neural.router import load_policy
from models.planners import get_planner
from models.problem import evaluate


def ratio_order(inst):
    """Decreasing prize/demand (zero demand first, ties by index)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(inst.demand > 0, inst.prize / inst.demand, np.inf)
    return np.lexsort((np.arange(inst.num_targets), -ratio))


def nearest_order(inst):
    """Increasing distance from the mean start base."""
    return np.argsort(np.linalg.norm(inst.xy - inst.start.mean(0), axis=1), kind="stable")


ORDERS = {"sweep": alloc_env.target_order, "prize/demand": ratio_order, "nearest": nearest_order}


def cheapest_insertion(instances):
    """Labels of the cheapest-insertion policy in the environment's current order."""
    batch = build_alloc_batch(instances)
    return AllocEnv(batch).labels(insertion_actions(batch))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="80,200,300")
    parser.add_argument("--uavs", type=int, default=6)
    parser.add_argument("--count", type=int, default=5)
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args()
    torch.set_num_threads(1)
    router = load_policy(None, "cpu")
    default = alloc_env.target_order
    print("| N | order | J (insertion) | VA % | J kmeans+trans-greedy |")
    print("| ---: | :--- | ---: | ---: | ---: |")
    for n in (int(s) for s in args.sizes.split(",")):
        instances = generate_set(GeneratorConfig(num_targets=n, num_uavs=args.uavs), args.count, args.seed)
        kmeans = get_planner("kmeans+trans-greedy")
        reference = np.mean([evaluate(i, kmeans.solve(i, 3.0, 0)).objective for i in instances])
        for name, order in ORDERS.items():
            alloc_env.target_order = order
            try:
                labels = cheapest_insertion(instances)
            finally:
                alloc_env.target_order = default
            values, _ = routed_objectives(instances, labels, router)
            va = 100 * np.mean([np.mean(lab == -1) for lab in labels])
            print(f"| {n} | {name} | {values.mean():.2f} | {va:.1f} | {reference:.2f} |", flush=True)


if __name__ == "__main__":
    main()
