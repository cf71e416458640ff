"""One heavy no-fly-zone mission through a real service: its wall time, the server's peak memory, and
how long ``/livez`` takes to answer meanwhile.

    python -m scripts.bench_zone_service --targets 1000 --uavs 10 --zones 200 --vertices 100 --budget 10

Starts ``uavplan serve`` on a free loopback port with a throwaway SQLite file (its own process, ended
by PID at the end), POSTs the mission of :func:`scripts.bench_zone_mission.request`, probes
``/livez`` every 0.1 s (the mission once a second) until it is finished, and prints the mission's status (and
``error_code``), its wall time from the POST, the slowest ``/livez`` answer and the server's peak
resident memory (``VmHWM``).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from scripts.bench_zone_mission import mission_arguments, request

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _peak_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    args = mission_arguments(__doc__.splitlines()[0]).parse_args()
    body = request(args.targets, args.uavs, args.zones, args.vertices, args.seed, args.budget)
    port, tmp = _free_port(), tempfile.mkdtemp(prefix="uavplan-zones-")
    env = {**os.environ, "DATABASE_URL": f"sqlite:///{tmp}/zones.db", "MAX_TARGETS": "10000", "MAX_UAVS": "200"}
    server = subprocess.Popen(
        [sys.executable, "-c", "import sys; from app.cli import main; sys.exit(main())", "serve", "--port", str(port)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        with httpx.Client(base_url=url, timeout=30) as client:
            deadline = time.monotonic() + 120
            while True:
                try:
                    if client.get("/readyz").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline:
                    raise SystemExit("the service did not become ready")
                time.sleep(0.2)
            t0 = time.monotonic()
            answer = client.post("/plan?wait=false", json=body.model_dump(mode="json", exclude_none=True))
            if answer.status_code not in (201, 202):
                raise SystemExit(f"POST /plan answered {answer.status_code}: {answer.text[:500]}")
            mission_id, slowest, probes = answer.json()["id"], 0.0, 0
            while True:
                t = time.monotonic()
                client.get("/livez").raise_for_status()
                slowest, probes = max(slowest, time.monotonic() - t), probes + 1
                if probes % 10 == 0:  # the mission once a second (reading it re-validates its zones)
                    mission = client.get(f"/missions/{mission_id}").json()
                    if mission["status"] in ("done", "failed"):
                        break
                time.sleep(0.1)
            wall = time.monotonic() - t0
            summary = mission.get("summary") or {}
            print(
                f"{args.targets} targets, {args.uavs} UAVs, {args.zones} zones x {args.vertices} vertices, budget "
                f"{args.budget:g} s: {mission['status']} {mission.get('error_code') or ''} in {wall:.1f} s "
                f"(served {summary.get('served', '-')}); slowest /livez {slowest * 1000:.0f} ms; "
                f"server peak RSS {_peak_mib(server.pid):,.0f} MiB"
            )
            if summary.get("timings"):
                print("timings: " + ", ".join(f"{k} {v:.1f}" for k, v in summary["timings"].items()))
            if mission.get("error"):
                print(f"error: {mission['error']}")
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=30)


if __name__ == "__main__":
    main()
