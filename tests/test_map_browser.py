"""The map page in a real browser: headless Chromium draws one route per UAV with no console error.

Needs Debian's ``chromium`` (``apt-get install -y chromium``); skipped without it. The page is
served from 127.0.0.1 (the vendored app/static and the generated HTML), loaded with
``--dump-dom`` (what it drew is on ``<body data-...>``; console messages go to stderr with
``--enable-logging=stderr``) and photographed to docs/map.png.
"""

from __future__ import annotations

import functools
import re
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from test_mapview import sample_collection

from app.mapview import map_html

ROOT = Path(__file__).parents[1]
CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium)")


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@pytest.fixture
def site(tmp_path) -> Iterator[tuple[str, Path]]:
    """An HTTP server on 127.0.0.1 serving app/static at /static and tmp_path's files at /."""
    (tmp_path / "static").symlink_to(ROOT / "app" / "static", target_is_directory=True)
    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(tmp_path)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_port}", tmp_path
    server.shutdown()
    server.server_close()


def chromium(url: str, profile: Path, *args: str) -> subprocess.CompletedProcess:
    """Headless Chromium on ``url`` (no sandbox: CI runs as root), given 5 s of virtual time."""
    command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={profile}"]
    command += ["--enable-logging=stderr", "--v=0", "--virtual-time-budget=5000", *args, url]
    return subprocess.run(command, capture_output=True, text=True, timeout=90, check=False)


def drawn(dom: str) -> dict[str, str]:
    """The data-* attributes of <body> in a dumped DOM."""
    body = re.search(r"<body([^>]*)>", dom).group(1)
    return dict(re.findall(r'data-([a-z]+)="([^"]*)"', body))


def test_map_draws_one_route_per_uav_without_errors(site, tmp_path):
    """Three UAVs fly: three routes, five targets and one zone drawn, no script or console error."""
    base, root = site
    (root / "map.html").write_text(map_html(sample_collection(), tile_url=None, static_prefix="/static"))
    run = chromium(f"{base}/map.html", tmp_path / "profile", "--dump-dom")
    assert drawn(run.stdout) == {"routes": "3", "targets": "5", "zones": "1", "errors": "", "ready": "1"}
    assert [line for line in run.stderr.splitlines() if ":CONSOLE" in line] == []
    shot = chromium(
        f"{base}/map.html",
        tmp_path / "profile",
        "--hide-scrollbars",
        "--window-size=1100,750",
        f"--screenshot={ROOT / 'docs' / 'map.png'}",
    )
    assert shot.returncode == 0 and (ROOT / "docs" / "map.png").stat().st_size > 10_000


def test_missing_leaflet_is_reported(site, tmp_path):
    """Served with the wrong static prefix, the page says Leaflet did not load (the check has teeth)."""
    base, root = site
    (root / "broken.html").write_text(map_html(sample_collection(), tile_url=None, static_prefix="/nowhere"))
    run = chromium(f"{base}/broken.html", tmp_path / "profile", "--dump-dom")
    state = drawn(run.stdout)
    assert state["ready"] == "0" and "could not load" in state["errors"] and "L is not defined" in state["errors"]


@pytest.fixture
def live_app(tmp_path) -> Iterator[str]:
    """The real app (embedded worker, SQLite) served by uvicorn on a free port of 127.0.0.1."""
    import socket

    import uvicorn
    from conftest_service import make_settings

    from app.main import create_app

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    app = create_app(make_settings(f"sqlite:///{tmp_path / 'map.db'}", tmp_path))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    import httpx

    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(f"{base}/readyz").status_code == 200:
                break
        except httpx.HTTPError:
            pass
        assert time.monotonic() < deadline, "the app did not become ready"
        time.sleep(0.2)
    yield base
    server.should_exit = True
    thread.join(timeout=10)


def test_map_served_by_the_app_draws_its_routes_and_zone(live_app, tmp_path):
    """GET /missions/{id}/map of a mission planned around a zone, loaded from the running app: one
    route, its targets and the zone drawn, Leaflet loaded from /static, no error."""
    import httpx
    from test_service_airspace import behind_the_wall

    mission = httpx.post(f"{live_app}/plan", json=behind_the_wall("pyvrp"), timeout=30).json()
    assert mission["status"] == "done"
    run = chromium(f"{live_app}/missions/{mission['id']}/map", tmp_path / "profile", "--dump-dom")
    assert drawn(run.stdout) == {"routes": "1", "targets": "6", "zones": "1", "errors": "", "ready": "1"}
