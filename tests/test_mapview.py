"""The mission map page (Leaflet, vendored) and its signed share links."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from app.core.security import check_share_token, make_share_token
from app.geo.airspace import airspace_in_frame, flown_lonlat
from app.geo.frame import geodesic_m, make_frame
from app.geo.mapview import PALETTE, map_html
from app.geo.zones import zone_features, zones_from_geojson

STATIC = Path(__file__).parents[1] / "app" / "api" / "static" / "vendor"
DEPOT = (8.535, 47.370)
ZONE = {"type": "Polygon", "coordinates": [[[8.545, 47.365], [8.552, 47.375], [8.552, 47.365], [8.545, 47.365]]]}
TARGETS = {  # id: (lon, lat, prize, demand, flown by)
    "T1": (8.560, 47.369, 3.0, 1.0, "UAV-1"),
    "T2": (8.558, 47.373, 2.0, 1.0, "UAV-1"),
    "T3": (8.538, 47.382, 1.0, 0.5, "UAV-2"),
    "T4": (8.530, 47.360, 1.5, 0.5, "UAV-3"),
    "T5": (8.551, 47.367, 5.0, 1.0, None),  # inside the zone: unserved
}


def sample_collection() -> dict:
    """A 3-UAV mission around Zurich with one triangular no-fly zone, in app.geo.geojson's shape: one
    LineString per UAV (detours included), one Point per target, the zone as a Polygon Feature."""
    zones = zones_from_geojson([{"type": "Feature", "id": "HOSPITAL", "geometry": ZONE}])
    frame = make_frame(np.array([DEPOT, *(t[:2] for t in TARGETS.values())]))
    air = airspace_in_frame(zones, frame, 50.0)
    features = []
    for uav in ("UAV-1", "UAV-2", "UAV-3"):
        ids = [i for i, t in TARGETS.items() if t[4] == uav]
        line = flown_lonlat(air, frame, np.array([DEPOT, *(TARGETS[i][:2] for i in ids), DEPOT]))
        properties = {
            "uav_id": uav,
            "distance_km": geodesic_m(line) / 1000,
            "load": sum(TARGETS[i][3] for i in ids),
            "prize": sum(TARGETS[i][2] for i in ids),
            "capacity": 5.0,
            "range_km": 20.0,
            "usage": sum(TARGETS[i][3] for i in ids) / 5.0,
            "targets": ids,
        }
        geometry = {"type": "LineString", "coordinates": line.tolist()}
        features.append({"type": "Feature", "geometry": geometry, "properties": properties})
    for i, (lon, lat, prize, demand, uav) in TARGETS.items():
        properties = {"target_id": i, "served": uav is not None, "uav_id": uav, "prize": prize, "demand": demand}
        if uav is None:
            properties["reason"] = "in_no_fly_zone"
        features.append(
            {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat]}, "properties": properties}
        )
    return {"type": "FeatureCollection", "features": features + zone_features(zones)}


def embedded(page: str) -> dict:
    """The FeatureCollection the page carries."""
    text = re.search(r'<script type="application/json" id="mission-data">(.*?)</script>', page, re.S).group(1)
    return json.loads(text)


def test_page_embeds_the_mission_and_loads_leaflet_from_the_static_prefix():
    """The page carries the FeatureCollection as JSON and links the vendored Leaflet, no CDN."""
    collection = sample_collection()
    page = map_html(collection, tile_url=None, static_prefix="/static/")
    assert embedded(page) == collection
    assert '<script src="/static/leaflet/leaflet.js"></script>' in page
    assert '<link rel="stylesheet" href="/static/leaflet/leaflet.css">' in page
    assert not re.search(r"(src|href)=\"https?://", page)  # no remote script or stylesheet
    assert '"tileUrl":null' in page and PALETTE[0] in page


def test_script_breakout_in_a_name_stays_inert():
    """A target id of ``</script><script>alert(1)</script>`` cannot close the JSON block."""
    evil = "</script><script>alert(1)</script>"
    collection = {"type": "FeatureCollection", "features": []}
    collection["features"].append(
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [8.5, 47.3]},
            "properties": {"target_id": evil},
        }
    )
    page = map_html(collection, tile_url=None, static_prefix="/static", title="<b>M</b>")
    assert evil not in page and page.count("</script>") == 5  # errors hook, leaflet, 2 JSON blocks, code
    assert "<title>&lt;b&gt;M&lt;/b&gt;</title>" in page
    assert embedded(page)["features"][0]["properties"]["target_id"] == evil


def test_tile_url_is_a_setting():
    """A tile URL, when set, is handed to the page as a string."""
    page = map_html(sample_collection(), tile_url="https://tiles.example/{z}/{x}/{y}.png", static_prefix="/s")
    assert '"tileUrl":"https://tiles.example/{z}/{x}/{y}.png"' in page


def test_not_a_feature_collection_is_refused():
    """The page draws a FeatureCollection, nothing else."""
    with pytest.raises(ValueError, match="must be a GeoJSON FeatureCollection"):
        map_html({"type": "Feature"}, tile_url=None, static_prefix="/static")


def test_leaflet_is_vendored_with_its_licence():
    """app/api/static/vendor/leaflet holds leaflet.js, leaflet.css, its marker images and its BSD licence."""
    names = {p.relative_to(STATIC / "leaflet").as_posix() for p in (STATIC / "leaflet").rglob("*") if p.is_file()}
    assert {"leaflet.js", "leaflet.css", "LICENSE", "images/marker-icon.png", "images/layers.png"} <= names
    assert "BSD 2-Clause" in (STATIC / "leaflet" / "LICENSE").read_text()
    assert "Leaflet 1.9.4" in (STATIC / "leaflet" / "leaflet.js").read_text()[:200]


# -- share tokens ------------------------------------------------------------------------------
def test_share_token_opens_its_mission_until_it_expires():
    """A token is valid for its mission and secret before its expiry, and for nothing else."""
    token = make_share_token("m-42", "secret", expires_at=1_000)
    assert token.startswith("1000.") and len(token) == 5 + 64
    assert check_share_token(token, "m-42", "secret", now=999)
    assert not check_share_token(token, "m-42", "secret", now=1_000)  # expired
    assert not check_share_token(token, "m-43", "secret", now=0)  # another mission
    assert not check_share_token(token, "m-42", "other", now=0)  # another secret
    assert not check_share_token("2000" + token[4:], "m-42", "secret", now=0)  # expiry pushed back
    assert not check_share_token("garbage", "m-42", "secret", now=0)
