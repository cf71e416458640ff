"""Time the obstacle-aware distance matrix: N targets + 2K bases, Z zones of V vertices each.

    python -m scripts.bench_airspace --targets 1000 --uavs 6 --zones 20 --vertices 20 --repeats 3

Zones are random star-shaped polygons (radius 0.02-0.05 of the unit square) and points uniform in
the unit square (the planning frame of app.geo.make_frame); prints the median of the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from shapely.geometry import Polygon

from models.airspace import Airspace


def random_zones(rng: np.random.Generator, count: int, vertices: int) -> list[Polygon]:
    """``count`` star-shaped polygons of ``vertices`` vertices each, inside [0.1, 0.9]^2."""
    zones: list[Polygon] = []
    while len(zones) < count:
        centre, radius = rng.uniform(0.1, 0.9, 2), rng.uniform(0.02, 0.05)
        angle = np.sort(rng.uniform(0, 2 * np.pi, vertices))
        reach = radius * rng.uniform(0.6, 1.0, vertices)
        zone = Polygon(np.column_stack([centre[0] + reach * np.cos(angle), centre[1] + reach * np.sin(angle)]))
        if zone.is_valid:
            zones.append(zone)
    return zones


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=1000)
    parser.add_argument("--uavs", type=int, default=6)
    parser.add_argument("--zones", type=int, default=20)
    parser.add_argument("--vertices", type=int, default=20)
    parser.add_argument("--margin", type=float, default=0.005)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    zones = random_zones(rng, args.zones, args.vertices)
    points = rng.uniform(0, 1, (args.targets + 2 * args.uavs, 2))
    times, corners, unreachable = [], 0, 0
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        air = Airspace(zones, margin=args.margin)  # built afresh: graph and all are timed
        dist = air.distance_matrix(points)
        times.append(time.perf_counter() - t0)
        corners, unreachable = len(air.corners), int((air.zone_of(points) >= 0).sum())
        assert dist.shape == (len(points), len(points))
    print(
        f"{len(points)} points, {args.zones} zones x {args.vertices} vertices ({corners} convex corners), "
        f"{unreachable} points in zones: median {statistics.median(times):.2f} s over {args.repeats} "
        f"(min {min(times):.2f}, max {max(times):.2f})"
    )


if __name__ == "__main__":
    main()
