"""Issue 17's measurement: does a retrain on the operator's own missions improve the served models?

An operator whose missions are unlike the synthetic training data (300-450 light deliveries
clustered in a city's districts, the depot at the edge of a 20 km area, two to four UAVs of large
capacity, so that each UAV's share is 100-200 targets where the router was trained on 10-80)
sends ``--stored`` missions through the real service (``POST /plan`` with the default planner).
Then ``POST /admin/retrain`` fine-tunes the active router on them (``--data``). Before and after,
``--eval`` missions of the same distribution that the service never stored are planned with
``kmeans+trans`` by the service's own ``plan_mission`` with the router version that was active,
and their objectives compared (Wilcoxon signed-rank test). Run it as

    python -m scripts.retrain_shift --out out/retrain_shift --steps 300 --markdown docs/bench/retrain_shift.md

With ``--model c-act`` it measures the allocator instead, on a shift where the allocation matters
(``allocator_mission``: 120-220 heavy deliveries in 4-8 districts, the depot at the edge, five to
eight UAVs of unlike capacities, where the synthetic allocator met three to six alike ones), scoring
``greedy+trans:polish=0`` (the networks' own plan, as the docs' figures were measured) with the active
router before and after:

    python -m scripts.retrain_shift --model c-act --out out/retrain_shift_cact --steps 300 --batch-size 24

Everything runs in this process: the app on a SQLite file in ``--out`` (its embedded worker trains
too), the shipped weights registered as the active version from a copy of ``weights/``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

ADMIN = "retrain-shift-admin"
#: The operator's area: 20 km x 20 km south-west of (8.40 E, 47.28 N) (about 0.27 x 0.18 degrees).
AREA = (8.40, 47.28, 0.265, 0.18)


def allocator_mission(seed: int, index: int, planner: str | None = None, budget_s: float = 2.0) -> dict:
    """Mission ``index`` of the allocator's shifted distribution as a POST /plan body (module docstring)."""
    return _shifted_mission(seed, index, planner, budget_s, targets=(120, 221), uavs=(5, 9), clusters=(4, 9),
                            cluster_std=0.06, demand=(0.05, 0.15), capacity=(0.6, 3.0), range_=(1.4, 2.4))  # fmt: skip


def operator_mission(seed: int, index: int, planner: str | None = None, budget_s: float = 2.0) -> dict:
    """Mission ``index`` of the operator's distribution as a POST /plan body (see the module docstring)."""
    return _shifted_mission(seed, index, planner, budget_s, targets=(300, 451), uavs=(2, 5), clusters=(3, 7),
                            cluster_std=0.05, demand=(0.02, 0.06), capacity=(3.0, 5.0), range_=(2.0, 3.0))  # fmt: skip


def _shifted_mission(
    seed: int,
    index: int,
    planner: str | None,
    budget_s: float,
    *,
    targets: tuple[int, int],
    uavs: tuple[int, int],
    clusters: tuple[int, int],
    cluster_std: float,
    demand: tuple[float, float],
    capacity: tuple[float, float],
    range_: tuple[float, float],
) -> dict:
    """Mission ``index`` of a clustered distribution with the depot at the west edge, drawn from
    ``default_rng([seed, index])``: the counts of targets, UAVs and clusters uniform in the half-open
    integer ranges ``targets``, ``uavs`` and ``clusters``, prizes in (0.2, 2.0)."""
    from models.generate import GeneratorConfig

    rng = np.random.default_rng([seed, index])
    config = GeneratorConfig(
        distribution="clustered",
        num_targets=int(rng.integers(*targets)),
        num_uavs=int(rng.integers(*uavs)),
        depot=(0.02, float(rng.uniform(0.2, 0.8))),
        num_clusters=int(rng.integers(*clusters)),
        cluster_std=cluster_std,
        demand=demand,
        prize=(0.2, 2.0),
        capacity=capacity,
        range=range_,
    )
    return _body(config, rng, planner, budget_s)


def _body(config, rng: np.random.Generator, planner: str | None, budget_s: float) -> dict:
    """The instance of ``config`` drawn from ``rng`` as a POST /plan body in the operator's area."""
    from models.generate import generate

    instance = generate(config, rng)
    lon0, lat0, dlon, dlat = AREA

    def lonlat(xy) -> dict:
        return {"lon": lon0 + float(xy[0]) * dlon, "lat": lat0 + float(xy[1]) * dlat}

    targets = [
        {"id": f"t{i}", **lonlat(xy), "prize": float(p), "demand": float(q)}
        for i, (xy, p, q) in enumerate(zip(instance.xy, instance.prize, instance.demand, strict=True))
    ]
    fleet = [
        {"id": f"u{k}", "capacity": float(q), "range_km": float(r) * 20.0}
        for k, (q, r) in enumerate(zip(instance.capacity, instance.range, strict=True))
    ]
    body = {"depot": lonlat(instance.depot), "targets": targets, "fleet": fleet, "time_budget_s": budget_s}
    return body | ({"planner": planner} if planner else {})


#: Per model: the kind of its versions, the planner that serves it, the shifted distribution.
MODELS = {
    "router": ("router", "kmeans+trans", operator_mission),
    "c-act": ("allocator", "greedy+trans:polish=0", allocator_mission),
}


def objectives(bodies: list[dict], budget_s: float, router=None, allocator=None) -> np.ndarray:
    """The service's objective of each mission planned (its planner) with versions ``router`` and ``allocator``."""
    from app.api.schemas import MissionCreate
    from app.service.planning import plan_mission

    out = []
    for body in bodies:
        result = plan_mission(MissionCreate.model_validate(body), time_budget_s=budget_s, overhead_s=0.3, seed=0,
                              router=router, allocator=allocator, device="cpu")  # fmt: skip
        out.append(result.objective)
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/retrain_shift"))
    parser.add_argument("--stored", type=int, default=300, help="missions sent through POST /plan (default 300)")
    parser.add_argument("--eval", type=int, default=20, help="unseen missions scored before and after (20)")
    parser.add_argument("--steps", type=int, default=300, help="retraining steps (default 300)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--data", default="missions", choices=("missions", "mix"))
    parser.add_argument("--budget", type=float, default=2.0, help="time budget per mission, s (default 2)")
    parser.add_argument("--model", default="router", choices=tuple(MODELS), help="model to retrain (router)")
    parser.add_argument("--markdown", type=Path, help="write the result table here")
    parser.add_argument("--store-only", action="store_true", help="store the missions, then stop")
    args = parser.parse_args()

    from fastapi.testclient import TestClient
    from scipy.stats import wilcoxon

    from app.core.config import Settings
    from app.main import create_app
    from app.service.planning import VersionFile

    args.out = args.out.resolve()  # versions are registered with absolute paths: any working directory reads them
    args.out.mkdir(parents=True, exist_ok=True)
    weights = args.out / "weights"
    if not weights.exists():
        shutil.copytree(Path(__file__).resolve().parents[1] / "weights", weights)
    settings = Settings(database_url=f"sqlite:///{args.out / 'missions.db'}", weights_dir=weights, admin_token=ADMIN,
                        max_time_budget_s=10, device="cpu")  # fmt: skip
    auth = {"Authorization": f"Bearer {ADMIN}"}
    kind, planner, make = MODELS[args.model]
    eval_bodies = [make(2, i, planner, budget_s=args.budget) for i in range(args.eval)]
    with TestClient(create_app(settings)) as client:
        while client.get("/readyz").status_code != 200:
            time.sleep(0.2)
        active = {v["kind"]: v for v in client.get("/models").json()["data"] if v["active"]}
        files = {k: VersionFile(v["id"], v["name"], weights / f"{v['name']}.pt") for k, v in active.items()}
        stored = client.get("/missions?limit=1").json()["count"]
        t0 = time.perf_counter()
        for i in range(stored, args.stored):  # resumable: missions already stored are not sent again
            mission = client.post("/plan", json=make(1, i, budget_s=args.budget)).json()
            while mission["status"] in ("queued", "running"):
                time.sleep(0.1)
                mission = client.get(f"/missions/{mission['id']}").json()
            if i % 50 == 0:
                print(f"stored mission {i}: {mission['status']}", flush=True)
        print(f"{args.stored} missions stored ({time.perf_counter() - t0:.0f} s)", flush=True)
        if args.store_only:
            return
        j_before = objectives(eval_bodies, args.budget, files["router"], files.get("allocator"))
        print(f"before: mean J {j_before.mean():.4f} on {args.eval} unseen missions", flush=True)
        body = {"model": args.model, "steps": args.steps, "batch_size": args.batch_size, "data": args.data}
        run = client.post("/admin/retrain", json=body, headers=auth).json()
        t1 = time.perf_counter()
        while (run := client.get(f"/admin/training-runs/{run['id']}", headers=auth).json())["status"] in (
            "queued",
            "running",
        ):
            time.sleep(10)
            print(f"run {run['id']}: {run['status']} {run['progress']}", flush=True)
        wall = time.perf_counter() - t1
        print(json.dumps(run, indent=1), flush=True)
        [after] = [v for v in client.get("/models").json()["data"] if v["active"] and v["kind"] == kind]
    if run["model_version_id"] is None:
        raise SystemExit(f"the run registered no version: {run['status']} {run['error']}")
    name = f"{kind}-run{run['id']}"
    files[kind] = VersionFile(run["model_version_id"], name, weights / f"{name}.pt")
    j_after = objectives(eval_bodies, args.budget, files["router"], files.get("allocator"))
    print(f"after: mean J {j_after.mean():.4f} on {args.eval} unseen missions", flush=True)
    gain = j_after.mean() / j_before.mean() - 1
    p = wilcoxon(j_after, j_before).pvalue
    if run["baseline_val_reward"] is None or run["baseline_holdout_objective"] is None:
        raise SystemExit("the active version could not be scored: the comparison is void (see the log)")
    synthetic = run["val_reward"] / run["baseline_val_reward"] - 1
    held = settings.holdout_missions
    ahead = int((j_after > j_before).sum())
    rows = [
        ("stored missions (training + held out)", f"{args.stored} ({args.stored - held} + {held})"),
        ("retraining", f"{args.steps} steps x {args.batch_size}, data `{args.data}`, from the active {kind}"),
        ("retraining wall time (pool, training, scoring)", f"{wall / 60:.1f} min"),
        ("activated", f"{run['activated']} (active after: {after['name']})"),
        (
            "held-out missions, mean J new / active",
            f"{run['holdout_objective']:.4f} / {run['baseline_holdout_objective']:.4f}",
        ),
        (
            "fixed synthetic set, reward new / active",
            f"{run['val_reward']:.4f} / {run['baseline_val_reward']:.4f} ({100 * synthetic:+.2f} %)",
        ),
        (
            f"{args.eval} unseen missions, `{planner}` mean J before / after",
            f"{j_before.mean():.4f} / {j_after.mean():.4f} ({100 * gain:+.2f} %, Wilcoxon p = {p:.3g}, "
            f"{ahead}/{args.eval} ahead)",
        ),
    ]
    table = "| | |\n| :--- | :--- |\n" + "".join(f"| {a} | {b} |\n" for a, b in rows)
    print(table)
    if args.markdown:
        command = (
            f"python -m scripts.retrain_shift --model {args.model} --out {args.out} --stored {args.stored} "
            f"--eval {args.eval} "
            f"--steps {args.steps} --batch-size {args.batch_size} --data {args.data} --budget {args.budget}"
        )
        args.markdown.write_text(f"Command: `{command} --markdown {args.markdown}`\n\n{table}")


if __name__ == "__main__":
    main()
