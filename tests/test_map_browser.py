"""The map page in a real browser: headless Chromium draws one route per UAV with no console error.

Needs Debian's ``chromium`` (``apt-get install -y chromium``); skipped without it. The page is
served from 127.0.0.1 (the vendored app/api/static/vendor and the generated HTML), loaded with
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

from app.geo.mapview import map_html

ROOT = Path(__file__).parents[1]
CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium)")


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@pytest.fixture
def site(tmp_path) -> Iterator[tuple[str, Path]]:
    """An HTTP server on 127.0.0.1 serving app/api/static/vendor at /static and tmp_path's files at /."""
    (tmp_path / "static").symlink_to(ROOT / "app" / "api" / "static" / "vendor", target_is_directory=True)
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


def drawn_cleanly(routes: int, targets: int, zones: int, downloads: int) -> dict[str, str]:
    """What <body> says of a map that drew these counts, ready and with no error."""
    counts = {"routes": routes, "targets": targets, "zones": zones, "downloads": downloads}
    return {**{name: str(n) for name, n in counts.items()}, "errors": "", "ready": "1"}


def test_map_draws_one_route_per_uav_without_errors(site, tmp_path):
    """Three UAVs fly: three routes, five targets and one zone drawn, no script or console error."""
    base, root = site
    (root / "map.html").write_text(map_html(sample_collection(), tile_url=None, static_prefix="/static"))
    run = chromium(f"{base}/map.html", tmp_path / "profile", "--dump-dom")
    assert drawn(run.stdout) == drawn_cleanly(routes=3, targets=5, zones=1, downloads=0)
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
    # one UAV: its .plan and .waypoints, the mission's KML, GPX and GeoJSON
    assert drawn(run.stdout) == drawn_cleanly(routes=1, targets=6, zones=1, downloads=5)


class DevTools:
    """Headless Chromium driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
    commands in on fd 3, answers and events out on fd 4, each JSON message ended by NUL)."""

    def __init__(self, profile: Path) -> None:
        import os

        to_browser, self._out = os.pipe()
        self._in, from_browser = os.pipe()

        def wire() -> None:  # in the child: fd 3 reads our commands, fd 4 writes its answers
            reading, writing = os.dup(to_browser), os.dup(from_browser)  # out of the way of 3 and 4
            os.dup2(reading, 3)
            os.dup2(writing, 4)

        command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={profile}"]
        command += ["--remote-debugging-pipe", "--no-first-run", "about:blank"]
        self.process = subprocess.Popen(
            command, preexec_fn=wire, close_fds=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )  # close_fds would close 3 and 4 after wire() ran
        os.close(to_browser)
        os.close(from_browser)
        self._buffer = b""
        self._next = 0
        self.events: list[dict] = []
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]

    def _read(self, timeout: float) -> dict:
        import json
        import os
        import select

        while b"\0" not in self._buffer:
            ready, _, _ = select.select([self._in], [], [], timeout)
            assert ready, "chromium did not answer"
            chunk = os.read(self._in, 1 << 16)
            assert chunk, "chromium closed its pipe"
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, params: dict | None = None, *, page: bool = False, timeout: float = 60) -> dict:
        """Send one command (to the page's session with ``page``) and wait for its answer; events that
        arrive meanwhile are kept in ``events``."""
        import json
        import os

        self._next += 1
        message = {"id": self._next, "method": method, "params": params or {}}
        if page:
            message["sessionId"] = self.session
        os.write(self._out, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            answer = self._read(max(deadline - time.monotonic(), 0.01))
            if answer.get("id") == self._next:
                assert "error" not in answer, answer
                return answer["result"]
            self.events.append(answer)

    def evaluate(self, expression: str):
        return self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True}, page=True)[
            "result"
        ].get("value")

    def wait_for(self, expression: str, timeout: float = 60):
        """Poll ``expression`` in the page until it is truthy (a generous timeout: the machine is loaded)."""
        deadline = time.monotonic() + timeout
        while not (value := self.evaluate(expression)):
            assert time.monotonic() < deadline, f"{expression} stayed false"
            time.sleep(0.1)
        return value

    def requested(self) -> list[str]:
        """Every URL the page sent a request for so far: Network.requestWillBeSent events, less those the
        page's Content-Security-Policy blocked (Network.loadingFailed, blockedReason csp: never sent)."""
        self.evaluate("1")  # collect the events that arrived
        blocked = {
            e["params"]["requestId"]
            for e in self.events
            if e.get("method") == "Network.loadingFailed" and e["params"].get("blockedReason") == "csp"
        }
        return [
            e["params"]["request"]["url"]
            for e in self.events
            if e.get("method") == "Network.requestWillBeSent" and e["params"]["requestId"] not in blocked
        ]

    def close(self) -> None:
        import contextlib
        import os

        with contextlib.suppress(Exception):
            self.call("Browser.close", timeout=10)
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=10)
        os.close(self._in)
        os.close(self._out)


@pytest.fixture
def devtools(tmp_path) -> Iterator[DevTools]:
    browser = DevTools(tmp_path / "devtools-profile")
    yield browser
    browser.close()


def test_map_download_menu_gives_a_waypoints_file(live_app, tmp_path, devtools):
    """On the served map page a click on the UAV's '.waypoints' link downloads a file that pymavlink
    loads: home, take-off, the targets and detours, return to launch."""
    import httpx
    from pymavlink import mavutil
    from pymavlink.mavwp import MAVWPLoader
    from test_service_airspace import behind_the_wall

    mission = httpx.post(f"{live_app}/plan", json=behind_the_wall("pyvrp"), timeout=30).json()
    assert mission["status"] == "done"
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    devtools.call("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)})
    devtools.call("Page.enable", page=True)
    devtools.call("Page.navigate", {"url": f"{live_app}/missions/{mission['id']}/map"}, page=True)
    devtools.wait_for("document.body && document.body.dataset.ready === '1'")
    assert devtools.evaluate("document.body.dataset.errors") == ""
    devtools.evaluate('document.querySelector(\'a[data-uav="UAV-1"][data-format="waypoints"]\').click()')
    deadline = time.monotonic() + 60
    name = f"{mission['id']}-UAV-1.waypoints"
    while not (downloads / name).exists():  # Chromium writes a .crdownload first and renames it when done
        assert time.monotonic() < deadline, f"no download: {list(downloads.iterdir())}"
        time.sleep(0.1)
    loader = MAVWPLoader()
    loader.load(str(downloads / name))
    commands = [loader.wp(i).command for i in range(loader.count())]
    m = mavutil.mavlink
    assert commands[:2] == [m.MAV_CMD_NAV_WAYPOINT, m.MAV_CMD_NAV_TAKEOFF]
    assert commands[-1] == m.MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert commands.count(m.MAV_CMD_DO_GRIPPER) == len(mission["summary"]["uavs"][0]["targets"])


@pytest.mark.parametrize(("page", "rendered"), [("/docs", ".swagger-ui .info .title"), ("/redoc", "h1")])
def test_api_docs_render_offline(live_app, devtools, page, rendered):
    """/docs (Swagger UI) and /redoc render the service's title in headless Chromium, and every request
    the page sends goes to the service itself (no CDN, no web fonts; ReDoc's vendor logo is blocked
    by the page's Content-Security-Policy before it is sent)."""
    devtools.call("Network.enable", page=True)
    devtools.call("Page.navigate", {"url": f"{live_app}{page}"}, page=True)
    title = devtools.wait_for(f"(document.querySelector({rendered!r}) || {{}}).textContent")
    assert title.startswith("uavplan")
    requested = devtools.requested()
    assert f"{live_app}/openapi.json" in requested
    assert [url for url in requested if not url.startswith((live_app, "data:", "blob:"))] == []
