"""POST /plan of 300 WGS84 targets around the paper's Yuelu District, 6 UAVs, time_budget_s = 10.

    .venv/bin/python scripts/post_plan_300.py http://127.0.0.1:8000 [PLANNER]

Prints the status, the wall time of the request and the summary; then, from the GeoJSON, the number
of target points (and unique ones), the route count and the largest geodesic length / range_km ratio.
"""

from __future__ import annotations

import json
import sys
import time

import httpx
import numpy as np


def main() -> None:
    base = sys.argv[1]
    rng = np.random.default_rng(3)
    lon0, lat0 = 112.93, 28.23
    targets = [
        {"id": f"T{i}", "lon": lon0 + rng.uniform(-0.1, 0.1), "lat": lat0 + rng.uniform(-0.09, 0.09),
         "prize": float(rng.uniform(0.5, 1.5)), "demand": float(rng.uniform(0.5, 1.5))}
        for i in range(300)
    ]  # fmt: skip
    fleet = [
        {"id": f"UAV-{k}", "capacity": float(rng.uniform(12, 24)), "range_km": float(rng.uniform(30, 50))}
        for k in range(6)
    ]
    body = {"depot": {"lon": lon0, "lat": lat0}, "targets": targets, "fleet": fleet, "time_budget_s": 10}
    if len(sys.argv) > 2:
        body["planner"] = sys.argv[2]
    start = time.perf_counter()
    response = httpx.post(base + "/plan", json=body, timeout=60)
    wall = time.perf_counter() - start
    mission = response.json()
    print(response.status_code, f"wall {wall:.2f} s", mission.get("status"), json.dumps(mission.get("summary"))[:400])
    geojson = httpx.get(f"{base}/missions/{mission['id']}/routes.geojson").json()
    points = [f for f in geojson["features"] if f["geometry"]["type"] == "Point"]
    routes = [f for f in geojson["features"] if f["geometry"]["type"] == "LineString"]
    range_km = {u["id"]: u["range_km"] for u in fleet}
    worst = max(r["properties"]["distance_km"] / range_km[r["properties"]["uav_id"]] for r in routes)
    unique = len({p["properties"]["target_id"] for p in points})
    print(f"points {len(points)} unique {unique} routes {len(routes)} max distance/range {worst:.4f}")


if __name__ == "__main__":
    main()
