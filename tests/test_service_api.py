"""The web service through httpx against the real app, on SQLite and on PostgreSQL."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest_service import ADMIN_TOKEN, make_settings, wait_ready
from fastapi.testclient import TestClient

from app.geo.frame import GEOD
from app.main import create_app


def zurich_targets(count: int, seed: int, spread: tuple[float, float], demand: float) -> list[dict]:
    """``count`` targets T0, T1, ... of prize 1 and ``demand``, uniform within +-``spread`` (degrees
    of longitude, latitude) of the Zurich depot (8.54, 47.37)."""
    rng, (dlon, dlat) = np.random.default_rng(seed), spread
    return [
        {"id": f"T{i}", "lon": 8.54 + rng.uniform(-dlon, dlon), "lat": 47.37 + rng.uniform(-dlat, dlat),
         "prize": 1.0, "demand": demand}
        for i in range(count)
    ]  # fmt: skip


def zurich_small() -> dict:
    """Ten targets within ~3 km of a Zurich depot, one too heavy (100 kg) and one 200 km away (Munich);
    two UAVs of 5 kg and 20 km."""
    targets = zurich_targets(10, seed=7, spread=(0.04, 0.03), demand=0.8)
    targets += [
        {"id": "HEAVY", "lon": 8.545, "lat": 47.372, "prize": 5.0, "demand": 100.0},
        {"id": "FAR", "lon": 11.58, "lat": 48.14, "prize": 5.0, "demand": 0.1},
    ]
    fleet = [
        {"id": "UAV-1", "capacity": 5.0, "range_km": 20.0},
        {"id": "UAV-2", "capacity": 5.0, "range_km": 20.0, "start": {"lon": 8.50, "lat": 47.36},
         "end": {"lon": 8.50, "lat": 47.36}},
    ]  # fmt: skip
    return {"depot": {"lon": 8.54, "lat": 47.37}, "targets": targets, "fleet": fleet, "time_budget_s": 1}


def geodesic_km(coords: list[list[float]]) -> float:
    lon, lat = np.array(coords).T
    return float(np.sum(GEOD.inv(lon[:-1], lat[:-1], lon[1:], lat[1:])[2])) / 1000


@pytest.mark.slow
def test_plan_then_geojson_end_to_end(client):
    """POST /plan answers 201 with a feasible plan; its GeoJSON has one line per UAV within range and
    capacity, and every target once as a point, served or not with its reason."""
    body = zurich_small()
    started = time.monotonic()
    response = client.post("/plan", json=body)
    assert response.status_code == 201, response.text
    assert time.monotonic() - started <= body["time_budget_s"] + 1.0
    mission = response.json()
    assert mission["status"] == "done"
    assert response.headers["location"].endswith(f"/missions/{mission['id']}")
    summary = mission["summary"]
    reasons = {u["target_id"]: u["reason"] for u in summary["unserved"]}
    assert reasons["HEAVY"] == "too_heavy" and reasons["FAR"] == "out_of_reach"
    assert summary["planner"] == "auto" and summary["model_version"] is None

    geo = client.get(f"/missions/{mission['id']}/routes.geojson")
    assert geo.status_code == 200
    assert geo.headers["content-type"] == "application/geo+json"
    collection = geo.json()
    assert collection["type"] == "FeatureCollection" and "crs" not in collection
    lines = [f for f in collection["features"] if f["geometry"]["type"] == "LineString"]
    points = [f for f in collection["features"] if f["geometry"]["type"] == "Point"]
    assert [f["properties"]["uav_id"] for f in lines] == ["UAV-1", "UAV-2"]
    assert sorted(p["properties"]["target_id"] for p in points) == sorted(t["id"] for t in body["targets"])
    demand = {t["id"]: t["demand"] for t in body["targets"]}
    for line, uav in zip(lines, body["fleet"], strict=True):
        props, coords = line["properties"], line["geometry"]["coordinates"]
        start = uav.get("start", body["depot"])
        assert coords[0] == [start["lon"], start["lat"]]  # [lon, lat] order
        if props["targets"]:
            assert geodesic_km(coords) == pytest.approx(props["distance_km"], rel=1e-9)
        assert props["distance_km"] <= uav["range_km"]
        assert props["load"] == pytest.approx(sum(demand[t] for t in props["targets"]))
        assert props["load"] <= uav["capacity"]
    flown = {t: line["properties"]["uav_id"] for line in lines for t in line["properties"]["targets"]}
    for point in points:
        target = point["properties"]["target_id"]
        assert point["properties"]["served"] == (target in flown)
        assert point["properties"]["uav_id"] == flown.get(target)
    assert summary["served"] == len(flown) == len(body["targets"]) - len(reasons)


@pytest.mark.slow
def test_wait_false_answers_202_with_location(client):
    """?wait=false answers 202 at once with the id and a Location that later shows the finished mission."""
    response = client.post("/plan?wait=false", json=zurich_small())
    assert response.status_code == 202
    assert response.json()["status"] in ("queued", "running")
    location = response.headers["location"]
    deadline = time.monotonic() + 10
    while (mission := client.get(location).json())["status"] != "done":
        assert time.monotonic() < deadline
        time.sleep(0.1)
    assert mission["id"] == response.json()["id"]
    assert mission["request"]["fleet"][0]["id"] == "UAV-1"


@pytest.mark.slow
def test_idempotent_retry_returns_same_mission(client):
    """A retry with the same Idempotency-Key returns the first mission (200), not a new one."""
    key = f"retry-{time.time_ns()}"
    first = client.post("/plan", json=zurich_small(), headers={"Idempotency-Key": key})
    again = client.post("/plan", json=zurich_small(), headers={"Idempotency-Key": key})
    assert (first.status_code, again.status_code) == (201, 200)
    assert again.json()["id"] == first.json()["id"]
    assert again.json()["summary"] == first.json()["summary"]


def test_idempotency_key_with_other_body_is_409(client):
    """The same Idempotency-Key with a different body is a conflict."""
    key = f"conflict-{time.time_ns()}"
    body = zurich_small()
    assert client.post("/plan?wait=false", json=body, headers={"Idempotency-Key": key}).status_code == 202
    body["time_budget_s"] = 2
    response = client.post("/plan?wait=false", json=body, headers={"Idempotency-Key": key})
    assert response.status_code == 409
    assert response.json() == {"detail": "Idempotency-Key was used with a different request"}


def test_missions_are_paginated(client):
    """GET /missions pages newest first, with the total count."""
    for _ in range(2):
        client.post("/plan?wait=false", json=zurich_small())
    page = client.get("/missions?skip=0&limit=2").json()
    rest = client.get("/missions?skip=2&limit=100").json()
    assert len(page["data"]) == 2 and page["count"] == rest["count"] >= 3
    assert len(page["data"]) + len(rest["data"]) == page["count"]
    assert page["data"][0]["created_at"] >= page["data"][1]["created_at"]


def test_unknown_mission_is_404(client):
    """An unknown id is 404 for the mission and its routes."""
    for path in ("/missions/nope", "/missions/nope/routes.geojson"):
        response = client.get(path)
        assert response.status_code == 404
        assert response.json() == {"detail": "Mission not found"}


def _with(change):
    body = zurich_small()
    change(body)
    return body


def _set(*path: str | int, value: object, reason: str) -> tuple:
    """A defect that sets the field at ``path`` (keys and list indices into the body) to ``value``:
    a 422 naming that field (``["body", *path]``) with ``reason`` in its message."""
    *inside, name = path

    def change(body: dict) -> None:
        item = body
        for key in inside:
            item = item[key]
        item[name] = value

    return change, ["body", *path], reason


BAD_INPUTS = {
    "latitude_over_90": _set("targets", 0, "lat", value=91.0, reason="less than or equal to 90"),
    "longitude_under_minus_180": _set("depot", "lon", value=-180.5, reason="greater than or equal to -180"),
    "nan_prize": _set("targets", 1, "prize", value=math.nan, reason="finite number"),
    "negative_demand": _set("targets", 2, "demand", value=-1.0, reason="greater than or equal to 0"),
    "infinite_range": _set("fleet", 0, "range_km", value=math.inf, reason="finite number"),
    "zero_capacity": _set("fleet", 0, "capacity", value=0, reason="greater than or equal to 0.001"),
    "capacity_over_a_million": _set("fleet", 0, "capacity", value=1e17, reason="less than or equal to 1000000"),
    "capacity_as_string": _set("fleet", 0, "capacity", value="10", reason="valid number"),
    "capacity_as_boolean": _set("fleet", 0, "capacity", value=True, reason="valid number"),
    "range_over_the_earths_circumference": _set(
        "fleet", 0, "range_km", value=1e308, reason="less than or equal to 40075.017"
    ),
    "prize_over_a_million": _set("targets", 0, "prize", value=1e308, reason="less than or equal to 1000000"),
    "demand_over_a_million": _set("targets", 0, "demand", value=1e16, reason="less than or equal to 1000000"),
    "id_as_number": _set("targets", 0, "id", value=7, reason="valid string"),
    "subnormal_budget": _set("time_budget_s", value=5e-324, reason="greater than or equal to 0.1"),
    "duplicate_target_id": (lambda b: b["targets"][1].update(id="T0"), ["body", "targets"], "duplicate target id 'T0'"),
    "duplicate_uav_id": (lambda b: b["fleet"][1].update(id="UAV-1"), ["body", "fleet"], "duplicate UAV id 'UAV-1'"),
    "empty_fleet": _set("fleet", value=[], reason="at least 1 item"),
    "zero_budget": _set("time_budget_s", value=0, reason="greater than or equal to 0.1"),
    "budget_over_limit": _set("time_budget_s", value=31, reason="at most 30 s is allowed"),
    "too_many_targets": (
        lambda b: b.update(targets=[{**b["targets"][0], "id": f"X{i}"} for i in range(401)]),
        ["body", "targets"],
        "at most 400 targets are allowed, got 401",
    ),
    "too_many_uavs": (
        lambda b: b.update(fleet=[{**b["fleet"][0], "id": f"U{i}"} for i in range(11)]),
        ["body", "fleet"],
        "at most 10 UAVs are allowed, got 11",
    ),
    "unknown_planner": _set("planner", value="magic", reason="unknown planner 'magic'"),
    "ablation_planner": _set("planner", value="mcts+trans-nova", reason="unknown planner 'mcts+trans-nova'"),
    "reference_planner": _set("planner", value="insertion+trans", reason="unknown planner 'insertion+trans'"),
    "unknown_field": _set("colour", value="red", reason="Extra inputs are not permitted"),
    "missing_depot": (lambda b: b.pop("depot"), ["body", "depot"], "Field required"),
}


@pytest.mark.parametrize("defect", list(BAD_INPUTS))
def test_bad_input_is_422_with_field_and_reason(client, defect):
    """Each defect is answered 422 naming the field (loc) and the reason (msg)."""
    change, loc, reason = BAD_INPUTS[defect]
    body = copy.deepcopy(_with(change))
    import json

    response = client.post("/plan", content=json.dumps(body), headers={"content-type": "application/json"})
    assert response.status_code == 422
    errors = response.json()["detail"]
    assert any(e["loc"] == loc and reason in e["msg"] for e in errors), errors


@pytest.mark.slow
def test_admin_routes_need_the_token(fresh_database_url, tmp_path):
    """/admin answers 401 without a bearer token, 403 with a wrong one, 202 with the right one."""
    settings = make_settings(fresh_database_url, tmp_path, embedded_worker=False)
    with TestClient(create_app(settings)) as admin_client:
        wait_ready(admin_client)
        assert admin_client.post("/admin/retrain", json={}).status_code == 401
        assert admin_client.post("/admin/retrain", json={}).json() == {"detail": "Not authenticated"}
        wrong = admin_client.post("/admin/retrain", json={}, headers={"Authorization": "Bearer nope"})
        assert (wrong.status_code, wrong.json()) == (403, {"detail": "Invalid admin token"})
        auth = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
        too_long = admin_client.post("/admin/retrain", json={"steps": settings.max_train_steps + 1}, headers=auth)
        assert too_long.status_code == 422
        accepted = admin_client.post("/admin/retrain", json={"model": "router", "steps": 2}, headers=auth)
        assert accepted.status_code == 202
        run = admin_client.get(f"/admin/training-runs/{accepted.json()['id']}", headers=auth)
        assert (run.status_code, run.json()["status"]) == (200, "queued")
        assert admin_client.get("/admin/training-runs/999999", headers=auth).status_code == 404
        assert admin_client.get("/admin/training-runs/1").status_code == 401


def test_models_lists_versions(client):
    """GET /models lists the versions (none shipped in the test weights folder)."""
    response = client.get("/models")
    assert response.status_code == 200
    assert response.json() == {"data": [], "count": 0}


@pytest.mark.slow
def test_web_layer_never_imports_torch():
    """Importing the app and building it imports neither torch nor any planner module."""
    code = (
        "import sys; from app.main import create_app; create_app();"
        "bad = [m for m in sys.modules if m == 'torch' or m.startswith('models.neural')];"
        "print(bad); sys.exit(bool(bad))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
