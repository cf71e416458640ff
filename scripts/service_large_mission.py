"""POST /plan of one large generated mission to a running service; prints the wall time and checks
every returned route geodesically (WGS84) against its UAV's range and capacity.

    uavplan serve --port 8000 &   # defaults: auto planner, MAX_TARGETS 10000
    python scripts/service_large_mission.py --url http://127.0.0.1:8000 --targets 5000 --uavs 50 --budget 60
"""

from __future__ import annotations

import argparse
import time

import httpx
import numpy as np
from pyproj import Geod

GEOD = Geod(ellps="WGS84")


def mission(targets: int, uavs: int, budget: float, seed: int) -> dict:
    """Targets uniform over ~45 x 45 km around a depot at a random point of the area."""
    rng = np.random.default_rng(seed)
    lon0, lat0 = 8.2, 47.1
    depot = {"lon": lon0 + float(rng.uniform(0, 0.6)), "lat": lat0 + float(rng.uniform(0, 0.4))}
    body = {
        "depot": depot,
        "targets": [
            {"id": f"T{i}", "lon": lon0 + float(rng.uniform(0, 0.6)), "lat": lat0 + float(rng.uniform(0, 0.4)),
             "prize": float(rng.integers(1, 10)), "demand": float(rng.uniform(0.1, 1.0))}
            for i in range(targets)
        ],
        "fleet": [{"id": f"U{k}", "capacity": float(rng.uniform(10, 30)), "range_km": float(rng.uniform(40, 90))}
                  for k in range(uavs)],
        "time_budget_s": budget,
    }  # fmt: skip
    return body


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000")
    parser.add_argument("--targets", type=int, default=5000)
    parser.add_argument("--uavs", type=int, default=50)
    parser.add_argument("--budget", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    body = mission(args.targets, args.uavs, args.budget, args.seed)
    started = time.monotonic()
    answer = httpx.post(f"{args.url}/plan", json=body, timeout=args.budget + 60)
    wall = time.monotonic() - started
    found = answer.json()
    print(f"POST /plan: {answer.status_code} {found.get('status')} in {wall:.1f} s (budget {args.budget:g} s)")
    if found.get("status") != "done":
        return
    summary = found["summary"]
    lines = httpx.get(f"{args.url}/missions/{found['id']}/routes.geojson", timeout=60).json()["features"]
    uav = {u["id"]: u for u in body["fleet"]}
    demand = {t["id"]: t["demand"] for t in body["targets"]}
    worst = 0.0
    for feature in lines:
        props = feature["properties"]
        if "uav_id" not in props or "targets" not in props:
            continue
        parts = feature["geometry"]["coordinates"]
        parts = parts if feature["geometry"]["type"] == "MultiLineString" else [parts]
        km = sum(float(np.sum(GEOD.inv(*np.array(p)[:-1].T, *np.array(p)[1:].T)[2])) for p in parts) / 1000
        load = sum(demand[t] for t in props["targets"])
        assert km <= uav[props["uav_id"]]["range_km"] + 1e-6, (props["uav_id"], km)
        assert load <= uav[props["uav_id"]]["capacity"] + 1e-9, (props["uav_id"], load)
        worst = max(worst, km / uav[props["uav_id"]]["range_km"])
    print(
        f"planner {summary['planner']}: objective {summary['objective']:.2f}, served {summary['served']}/"
        f"{summary['num_targets']}; every route within range and capacity geodesically (longest at "
        f"{100 * worst:.1f} % of its range); timings { ({k: round(v, 2) for k, v in summary['timings'].items()}) }"
    )


if __name__ == "__main__":
    main()
