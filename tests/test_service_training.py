"""Retraining, model versions and the switch of the active version, through the real app.

Training runs use configs/router_smoke.json on one torch thread for 2 steps; every test has a
database of its own (SQLite, then PostgreSQL).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from pathlib import Path

import pytest
from conftest_service import ADMIN_TOKEN, SMOKE_CONFIG, make_settings, wait_ready
from fastapi.testclient import TestClient

from app import crud, training
from app import worker as worker_module
from app.main import create_app
from app.tables import ModelVersion

AUTH = {"Authorization": f"Bearer {ADMIN_TOKEN}"}


def zurich_eight() -> dict:
    """Eight light targets within ~2 km of a Zurich depot, two UAVs of 5 kg and 20 km: kmeans+trans."""
    targets = [
        {"id": f"T{i}", "lon": 8.54 + 0.006 * (i % 4 - 1.5), "lat": 47.37 + 0.006 * (i // 4 - 0.5), "demand": 0.5}
        for i in range(8)
    ]
    fleet = [{"id": "UAV-1", "capacity": 5.0, "range_km": 20.0}, {"id": "UAV-2", "capacity": 5.0, "range_km": 20.0}]
    return {
        "depot": {"lon": 8.54, "lat": 47.37},
        "targets": targets,
        "fleet": fleet,
        "time_budget_s": 2,
        "planner": "kmeans+trans",
    }


@pytest.fixture(scope="module")
def trained_weights(tmp_path_factory) -> list[tuple[Path, dict]]:
    """Two tiny router weights files and their manifests (smoke config, 2 steps, seeds 0 and 1)."""
    import torch

    from models.neural import export_weights, load_config, train_router

    torch.set_num_threads(1)
    base = load_config(SMOKE_CONFIG)
    files = []
    for seed in (0, 1):
        run = tmp_path_factory.mktemp(f"run-seed{seed}")
        config = dataclasses.replace(base, steps=2, seed=seed, num_threads=1)
        train_router(config, run, resume=False, progress=False)
        manifest = export_weights(run, run / "router.pt")
        files.append((run / "router.pt", json.loads(manifest.read_text())))
    return files


def ship(weights: Path, weights_dir: Path, manifest_of: Path | None = None) -> None:
    """Put ``weights`` as router.pt into ``weights_dir``, with the manifest of ``manifest_of`` (default: its own)."""
    shutil.copyfile(weights, weights_dir / "router.pt")
    source = (manifest_of or weights).with_name("router.manifest.json")
    shutil.copyfile(source, weights_dir / "router.manifest.json")


def models(settings) -> list[dict]:
    with TestClient(create_app(settings)) as client:
        wait_ready(client)
        return client.get("/models").json()["data"]


def wait_run(client, run_id: int, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while (run := client.get(f"/admin/training-runs/{run_id}", headers=AUTH).json())["status"] not in (
        "done",
        "failed",
    ):
        assert time.monotonic() < deadline, run
        time.sleep(0.1)
    assert run["status"] == "done", run["error"]
    return run


def test_shipped_weights_are_registered_once_by_sha256(fresh_database_url, tmp_path, trained_weights):
    """router.pt with its manifest is registered at start-up with the manifest's validation reward,
    active as the only version; a restart adds nothing; a replaced router.pt is a new version, not
    active while the first one is, and the first keeps a copy of its own weights."""
    (first, first_manifest), (second, second_manifest) = trained_weights
    settings = make_settings(fresh_database_url, tmp_path, embedded_worker=False)
    ship(first, tmp_path)
    [shipped] = models(settings)
    assert shipped["name"] == f"router-shipped-{first_manifest['sha256'][:12]}"
    assert (shipped["sha256"], shipped["active"], shipped["training_run_id"]) == (first_manifest["sha256"], True, None)
    assert shipped["val_reward"] == first_manifest["final_metrics"]["best_val_reward"]
    assert shipped["val_set"] == crud.validation_set_key(first_manifest["config"])
    assert models(settings) == [shipped]

    ship(second, tmp_path)
    again, replacement = models(settings)
    assert again == shipped
    assert (replacement["sha256"], replacement["active"]) == (second_manifest["sha256"], False)
    assert crud.file_sha256(tmp_path / f"{shipped['name']}.pt") == first_manifest["sha256"]


def test_shipped_weights_with_a_foreign_manifest_are_not_registered(fresh_database_url, tmp_path, trained_weights):
    """A manifest whose sha256 is not router.pt's says nothing about it: no version is registered."""
    (first, _), (second, _) = trained_weights
    ship(first, tmp_path, manifest_of=second)
    assert models(make_settings(fresh_database_url, tmp_path, embedded_worker=False)) == []


def test_retrain_registers_a_version_and_activates_it_only_if_it_validates_as_well(
    fresh_database_url, tmp_path, monkeypatch
):
    """A retrain runs to the end in the worker and, with nothing to beat, its version becomes active;
    a kmeans+trans mission then records that version. A second retrain (the same training, so the
    same weights, but made to score 1.0 lower) is registered and not activated, both scores measured
    on the same validation set; the next mission still plans with the first version."""
    real_score = training.score_weights
    honest: set[str] = set()  # once set, every other weights file scores 1.0 below its real reward

    def score(weights, config):
        return real_score(weights, config) - (1.0 if honest and Path(weights).name not in honest else 0.0)

    monkeypatch.setattr(training, "score_weights", score)
    with TestClient(create_app(make_settings(fresh_database_url, tmp_path, max_train_steps=4))) as client:
        wait_ready(client)
        assert client.post("/admin/retrain", json={"steps": 5}, headers=AUTH).status_code == 422
        started = client.post("/admin/retrain", json={"model": "router", "steps": 2, "batch_size": 2}, headers=AUTH)
        assert started.status_code == 202, started.text
        first = wait_run(client, started.json()["id"])
        assert (first["progress"]["step"], first["progress"]["steps"]) == (2, 2)
        assert first["val_reward"] == pytest.approx(first["progress"]["best_val"], rel=1e-6)  # the trainer's routine
        assert (first["activated"], first["baseline_model_version_id"], first["baseline_val_reward"]) == (
            True,
            None,
            None,
        )
        [version] = client.get("/models").json()["data"]
        assert (version["id"], version["active"]) == (first["model_version_id"], True)
        assert (version["val_reward"], version["val_set"]) == (first["val_reward"], first["val_set"])
        mission = client.post("/plan", json=zurich_eight()).json()
        assert mission["summary"]["planner"] == "kmeans+trans"
        assert (mission["model_version_id"], mission["summary"]["model_version"]) == (version["id"], version["name"])

        honest.add(f"router-run{first['id']}.pt")
        second_id = client.post("/admin/retrain", json={"steps": 2, "batch_size": 2}, headers=AUTH).json()["id"]
        second = wait_run(client, second_id)
        assert (second["activated"], second["baseline_model_version_id"]) == (False, version["id"])
        assert second["val_set"] == first["val_set"]
        assert second["baseline_val_reward"] == pytest.approx(first["val_reward"], rel=1e-6)  # re-scored, same set
        assert second["val_reward"] == pytest.approx(first["val_reward"] - 1.0, rel=1e-6)
        listed = client.get("/models").json()
        assert [(v["id"], v["active"]) for v in listed["data"]] == [
            (version["id"], True),
            (second["model_version_id"], False),
        ]
        assert client.post("/plan", json=zurich_eight()).json()["model_version_id"] == version["id"]


def test_a_mission_in_flight_keeps_its_version_and_the_next_uses_the_new_one(
    fresh_database_url, tmp_path, trained_weights, monkeypatch
):
    """A version activated while a mission is being planned changes nothing for that mission (its
    version and weights file were read at job start); the next mission plans with the new one."""
    (first, _), (second, _) = trained_weights
    ship(first, tmp_path)
    app = create_app(make_settings(fresh_database_url, tmp_path))
    with TestClient(app) as client:
        wait_ready(client)
        [shipped] = client.get("/models").json()["data"]
        with app.state.sessions() as session:
            newer = ModelVersion(kind="router", name="router-newer", path=str(second), sha256=crud.file_sha256(second))
            session.add(newer)
            session.commit()
        real_plan, planned_with = worker_module.plan_mission, []

        def plan_mission(request, **options):
            planned_with.append(options["weights"])
            if len(planned_with) == 1:  # a retrain activates its version while this mission is in flight
                with app.state.sessions() as session:
                    crud.activate(session, newer.id)
            return real_plan(request, **options)

        monkeypatch.setattr(worker_module, "plan_mission", plan_mission)
        before = client.post("/plan", json=zurich_eight()).json()
        after = client.post("/plan", json=zurich_eight()).json()
        active = [v["name"] for v in client.get("/models").json()["data"] if v["active"]]
    assert (before["model_version_id"], before["summary"]["model_version"]) == (shipped["id"], shipped["name"])
    assert (after["model_version_id"], after["summary"]["model_version"]) == (newer.id, "router-newer")
    assert planned_with == [tmp_path / f"{shipped['name']}.pt", second]
    assert active == ["router-newer"]
