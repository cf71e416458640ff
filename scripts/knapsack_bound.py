"""An upper bound on J for the large-mission benchmark: the fractional knapsack of prizes.

Any plan serves targets whose demands fit the fleet's total capacity (Eq. (6)
summed over the UAVs), and J <= served prize (distance and balance only lower it).
The fractional knapsack over all targets by prize / demand therefore bounds J from
above; it ignores the ranges (Eq. (7)), the distance term and the split of the
capacity into UAVs, so no plan reaches it. Run as

    python scripts/knapsack_bound.py --sizes 1000:20,3000:40 --count 5

to print the bound of each mission of ``scripts/bench_large.py`` and each size's mean.
"""

from __future__ import annotations

import argparse

import numpy as np

from models.generate import PAPER_SEED
from models.problem import Instance


def knapsack_bound(instance: Instance) -> float:
    """Fractional-knapsack prize over all targets within the total (finite) capacity."""
    capacity = float(instance.capacity.sum())
    if not np.isfinite(capacity):
        return float(instance.prize.sum())
    order = np.argsort(-instance.prize / np.maximum(instance.demand, 1e-12), kind="stable")
    filled = np.cumsum(instance.demand[order])
    whole = int(np.searchsorted(filled, capacity, side="right"))
    bound = float(instance.prize[order[:whole]].sum())
    if whole < len(order):
        rest = capacity - (filled[whole - 1] if whole else 0.0)
        bound += rest / instance.demand[order[whole]] * instance.prize[order[whole]]
    return bound


def main() -> None:
    from bench_large import missions  # this folder is on sys.path when run as a script

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", required=True, help="N:K,N:K")
    parser.add_argument("--count", type=int, default=5)
    parser.add_argument("--seed", type=int, default=PAPER_SEED)
    args = parser.parse_args()
    for size in args.sizes.split(","):
        n, k = (int(v) for v in size.split(":"))
        bounds = [knapsack_bound(instance) for instance in missions(n, k, args.count, args.seed)]
        for index, bound in enumerate(bounds):
            print(f"n{n}-k{k} mission {index:03d}: bound {bound:.2f}")
        print(f"n{n}-k{k} mean of {len(bounds)}: {np.mean(bounds):.2f}")


if __name__ == "__main__":
    main()
