"""Two clients on one service: a heavy backlog from one, small missions from the other, timed.

    python -m scripts.bench_fairness --heavy 20 --heavy-targets 1000 --heavy-budget 60 \\
        --light 20 --light-targets 20 --light-budget 2 --workers 2 --running-work 60000

Starts a fresh PostgreSQL database (``--pg``, trust auth), ``uavplan serve --no-worker`` and
W ``uavplan worker`` processes (``--workers 0``: ``uavplan serve`` with its embedded workers, the
main one and the express one) with the keys ``heavy`` and ``light``. Client ``heavy`` queues its
whole backlog at once (``wait=false``); then client ``light`` plans its missions one after another
(``wait=true``), each timed from its ``created_at`` to its ``finished_at`` (the service's clock).
Prints, per light mission, that time over its budget, and the light missions' median and maximum;
then how many heavy missions ran meanwhile. ``--running-work`` is CLIENT_MAX_RUNNING_WORK.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
UAVPLAN = [sys.executable, "-c", "import sys; from app.cli import main; sys.exit(main())"]
KEYS = {"heavy": "heavy-key", "light": "light-key"}


def mission(rng: np.random.Generator, targets: int, uavs: int, budget: float) -> dict:
    """``targets`` targets uniform in a 20 km square around a Zurich depot, ``uavs`` UAVs that reach it."""
    lon = 8.54 + rng.uniform(-0.13, 0.13, targets)
    lat = 47.37 + rng.uniform(-0.09, 0.09, targets)
    return {
        "depot": {"lon": 8.54, "lat": 47.37},
        "targets": [
            {"id": f"T{i}", "lon": float(x), "lat": float(y), "demand": 0.2}
            for i, (x, y) in enumerate(zip(lon, lat, strict=True))
        ],
        "fleet": [{"id": f"U{k}", "capacity": 4.0, "range_km": 60.0} for k in range(uavs)],
        "time_budget_s": budget,
    }


def _port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _epoch(stamp: str) -> float:
    return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pg", default="postgresql://postgres@127.0.0.1:5432")
    parser.add_argument("--heavy", type=int, default=20)
    parser.add_argument("--heavy-targets", type=int, default=1000)
    parser.add_argument("--heavy-uavs", type=int, default=10)
    parser.add_argument("--heavy-budget", type=float, default=60.0)
    parser.add_argument("--light", type=int, default=20)
    parser.add_argument("--light-targets", type=int, default=20)
    parser.add_argument("--light-budget", type=float, default=2.0)
    parser.add_argument("--workers", type=int, default=2, help="uavplan worker processes; 0: the embedded ones")
    parser.add_argument("--running-work", type=float, default=60_000.0)
    parser.add_argument("--log", type=Path, default=Path(tempfile.gettempdir()) / "bench_fairness.log")
    args = parser.parse_args()

    import psycopg

    name = f"uavplan_fair_{uuid.uuid4().hex[:8]}"
    with psycopg.connect(f"{args.pg}/postgres", autocommit=True) as admin:
        admin.execute(f'CREATE DATABASE "{name}"')
    env = {
        **os.environ,
        "DATABASE_URL": f"postgresql+psycopg://{args.pg.removeprefix('postgresql://')}/{name}",
        "API_KEYS": ",".join(f"{k}:{v}" for k, v in KEYS.items()),
        "CLIENT_MAX_RUNNING_WORK": str(args.running_work),
        "WEIGHTS_DIR": str(ROOT / "weights"),
    }
    port = _port()
    url = f"http://127.0.0.1:{port}"
    log = args.log.open("ab")
    embedded = args.workers == 0  # the web process's own workers (the main one and the express one)
    serve = [*UAVPLAN, "serve", "--port", str(port), "--log-level", "warning", *([] if embedded else ["--no-worker"])]
    # one `uavplan worker` process each (a SIGTERM to `worker --processes N` would not reach its children)
    procs = [subprocess.Popen(serve, cwd=ROOT, env=env, stdout=log, stderr=log)]
    try:
        _until(lambda: httpx.get(f"{url}/livez", timeout=2).status_code == 200)  # migrated: start the workers
        procs += [subprocess.Popen([*UAVPLAN, "worker"], cwd=ROOT, env=env, stdout=log, stderr=log)
                  for _ in range(args.workers)]  # fmt: skip
        _until(lambda: httpx.get(f"{url}/readyz", timeout=2).json().get("workers", 0) >= max(args.workers, 1))
        rng = np.random.default_rng(2026)
        auth = {k: {"Authorization": f"Bearer {v}"} for k, v in KEYS.items()}
        with httpx.Client(base_url=url, timeout=args.light_budget + 600) as http:
            heavy = [
                http.post("/plan?wait=false", json=mission(rng, args.heavy_targets, args.heavy_uavs, args.heavy_budget),
                          headers=auth["heavy"])
                for _ in range(args.heavy)
            ]  # fmt: skip
            codes = [answer.status_code for answer in heavy]
            print(f"heavy: {args.heavy} x {args.heavy_targets} targets, {args.heavy_uavs} UAVs, "
                  f"{args.heavy_budget:g} s queued; answers {sorted(set(codes))}")  # fmt: skip
            time.sleep(2.0)  # the workers take up heavy missions first
            ratios = []
            for n in range(args.light):
                answer = http.post("/plan", json=mission(rng, args.light_targets, 3, args.light_budget),
                                   headers=auth["light"])  # fmt: skip
                body = answer.json()
                if body["status"] != "done":
                    body = _wait(http, body["id"], auth["light"])
                took = _epoch(body["finished_at"]) - _epoch(body["created_at"])
                ratios.append(took / args.light_budget)
                print(f"light {n + 1:2d}: {body['status']} in {took:6.2f} s = {ratios[-1]:.2f} x budget")
            size = f"{args.light} missions of {args.light_targets} targets"
            print(f"light: median {statistics.median(ratios):.2f} x, max {max(ratios):.2f} x its "
                  f"{args.light_budget:g} s budget ({size})")  # fmt: skip
            done = [
                http.get(f"/missions/{answer.json()['id']}", headers=auth["heavy"]).json()["status"]
                for answer in heavy
                if answer.status_code in (201, 202)
            ]
            print(f"heavy meanwhile: {done.count('done')} done, {done.count('running')} running, "
                  f"{done.count('queued')} queued, {done.count('failed')} failed")  # fmt: skip
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        with psycopg.connect(f"{args.pg}/postgres", autocommit=True) as admin:
            admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _until(condition, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if condition():
                return
        except (httpx.TransportError, ValueError):
            pass
        assert time.monotonic() < deadline, "the service did not start"
        time.sleep(0.5)


def _wait(http: httpx.Client, mission_id: str, headers: dict) -> dict:
    while (body := http.get(f"/missions/{mission_id}", headers=headers).json())["status"] not in ("done", "failed"):
        time.sleep(0.05)
    return body


if __name__ == "__main__":
    main()
