"""A mission's map: one self-contained HTML page drawn with the vendored Leaflet (app/api/static/vendor/leaflet).

:func:`map_html` renders a mission's GeoJSON FeatureCollection (:func:`app.geo.geojson.routes_geojson`,
plus no-fly zones from :func:`app.geo.zones.zone_features`): each UAV's route in its own colour,
served targets in their UAV's colour, unserved targets hollow grey, bases (each route's first and
last point, and any Point with ``base_id``) as black squares, no-fly zones (any Polygon or
MultiPolygon) in red; a popup per feature and a legend. On a timed mission the popups show the
times the GeoJSON carries: a route's take-off, landing and airborne minutes, a stop's ETA, start of
service and value, a target's window (UTC). Nothing is fetched at run time but
Leaflet from ``static_prefix`` and, only if ``tile_url`` is set, the basemap tiles; without tiles
the map is drawn on a blank background, fitted to the mission.

For tests and monitoring the page reports what it drew on ``<body>``: ``data-routes``,
``data-targets``, ``data-zones``, ``data-downloads`` (links in the download menu), ``data-errors``
(script and resource errors, ``|``-separated) and ``data-ready="1"`` once drawn; the same counts
are in ``window.uavplanMap``.

With ``downloads`` the page has a download menu (bottom left): per UAV its autopilot mission
(``.plan``, ``.waypoints``), and the mission's KML, GPX (and GeoJSON); each link is an
``<a download data-uav=... data-format=...>``.
"""

from __future__ import annotations

import html
import json

__all__ = ["PALETTE", "map_html"]

#: Route colours, one per UAV in fleet order (repeating after ten): Tableau 10.
PALETTE = (
    "#4e79a7",
    "#f28e2b",
    "#59a14f",
    "#b07aa1",
    "#edc948",
    "#76b7b2",
    "#ff9da7",
    "#9c755f",
    "#e15759",
    "#bab0ac",
)


def _script_json(value) -> str:
    """JSON safe inside a <script> element: no ``<``, ``>``, ``&`` or line separators left raw."""
    text = json.dumps(value, separators=(",", ":"), allow_nan=False)
    for raw, escaped in (("<", "\\u003c"), (">", "\\u003e"), ("&", "\\u0026"), ("\u2028", "\\u2028")):
        text = text.replace(raw, escaped)
    return text.replace("\u2029", "\\u2029")


def map_html(
    feature_collection: dict,
    *,
    tile_url: str | None,
    static_prefix: str,
    title: str = "Mission map",
    tile_attribution: str = "",
    downloads: dict | None = None,
) -> str:
    """The page for one mission.

    Parameters
    ----------
    feature_collection
        The mission's RFC 7946 FeatureCollection ([lon, lat] degrees).
    tile_url
        A Leaflet tile URL template (``https://tile.example/{z}/{x}/{y}.png``), or None: no basemap.
    static_prefix
        Where ``leaflet/leaflet.js`` and ``leaflet/leaflet.css`` are served, e.g. ``/static``.
    title
        The page title (escaped).
    tile_attribution
        Attribution shown for the tiles (plain text, escaped by Leaflet's caller here).
    downloads
        The download menu: ``{"uavs": {uav_id: [[format, url], ...]}, "mission": [[format, url], ...]}``
        (:func:`app.api.routes.exports.download_links`); None: no menu.
    """
    if feature_collection.get("type") != "FeatureCollection":
        raise ValueError("feature_collection must be a GeoJSON FeatureCollection.")
    prefix = html.escape(static_prefix.rstrip("/"), quote=True)
    options = {
        "tileUrl": tile_url,
        "attribution": html.escape(tile_attribution),
        "palette": list(PALETTE),
        "downloads": downloads,
    }
    return _PAGE.format(
        title=html.escape(title),
        prefix=prefix,
        data=_script_json(feature_collection),
        options=_script_json(options),
        script=_SCRIPT,
    )


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<script>
window.uavplanErrors = [];
window.addEventListener("error", function (e) {{
  var what = e.message || ("could not load " + ((e.target && (e.target.src || e.target.href)) || "a resource"));
  window.uavplanErrors.push(what);
  if (document.body) document.body.dataset.errors = window.uavplanErrors.join("|");
}}, true);
</script>
<link rel="stylesheet" href="{prefix}/leaflet/leaflet.css">
<script src="{prefix}/leaflet/leaflet.js"></script>
<style>
html, body, #map {{ height: 100%; margin: 0; }}
#map {{ background: #f7f7f4; }}
.legend {{ background: #fff; padding: 6px 10px; font: 13px/1.5 sans-serif; border-radius: 4px;
  box-shadow: 0 1px 4px rgba(0,0,0,.3); }}
.downloads a {{ margin-right: 6px; }}
.legend i {{ display: inline-block; width: 14px; height: 14px; margin-right: 6px; vertical-align: -2px; }}
</style>
</head>
<body data-routes="0" data-targets="0" data-zones="0" data-downloads="0" data-errors="" data-ready="0">
<div id="map"></div>
<script type="application/json" id="mission-data">{data}</script>
<script type="application/json" id="map-options">{options}</script>
<script>{script}</script>
</body>
</html>
"""

_SCRIPT = r"""
(function () {
  var data = JSON.parse(document.getElementById("mission-data").textContent);
  var opts = JSON.parse(document.getElementById("map-options").textContent);
  var map = L.map("map", {zoomSnap: 0.25});
  if (opts.tileUrl) L.tileLayer(opts.tileUrl, {attribution: opts.attribution, maxZoom: 19}).addTo(map);
  function esc(v) {
    return String(v === null || v === undefined ? "-" : v).replace(/[&<>"']/g, function (c) {
      return {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c];
    });
  }
  function num(v, d) { return typeof v === "number" ? v.toFixed(d) : esc(v); }
  function hms(v) { return typeof v === "string" ? esc(v.slice(11, 19)) + " UTC" : esc(v); }
  function timed(rows, p, more) {  // a timed mission's rows, only where the feature has them
    return rows.concat(more.filter(function (r) { return p[r[2]] !== undefined && p[r[2]] !== null; })
                           .map(function (r) { return [r[0], r[1](p[r[2]])]; }));
  }
  function table(rows) {
    var cells = rows.map(function (r) { return "<tr><th>" + r[0] + "</th><td>" + r[1] + "</td></tr>"; });
    return "<table>" + cells.join("") + "</table>";
  }
  var colour = {}, routes = [], targets = [], zones = [], bases = {}, drawn = {routes: 0, targets: 0, zones: 0};
  data.features.forEach(function (f) {
    var g = f.geometry || {}, p = f.properties || {};
    if (g.type === "Polygon" || g.type === "MultiPolygon") zones.push(f);
    else if ((g.type === "LineString" || g.type === "MultiLineString") && p.uav_id !== undefined) routes.push(f);
    else if (g.type === "Point" && p.base_id !== undefined) bases[g.coordinates.join(",")] = p.base_id;
    else if (g.type === "Point") targets.push(f);
  });
  routes.forEach(function (f, k) { colour[f.properties.uav_id] = opts.palette[k % opts.palette.length]; });
  var all = L.featureGroup().addTo(map);
  zones.forEach(function (f) {
    var p = f.properties || {};
    L.geoJSON(f, {style: {color: "#c0392b", weight: 1.5, fillColor: "#e74c3c", fillOpacity: 0.25, dashArray: "4 3"}})
      .bindPopup(table([["No-fly zone", esc(p.zone_id || p.id || p.name)], ["Restriction", esc(p.restriction)]]))
      .addTo(all);
    drawn.zones += 1;
  });
  routes.forEach(function (f) {
    var p = f.properties;
    var c = f.geometry.type === "LineString" ? f.geometry.coordinates : [].concat.apply([], f.geometry.coordinates);
    if (c.length) {
      [c[0], c[c.length - 1]].forEach(function (xy) {
        var key = xy.join(",");
        if (!(key in bases)) bases[key] = null;
      });
    }
    if (!p.targets || !p.targets.length) return;  // a UAV that stays on the ground draws nothing
    L.geoJSON(f, {style: {color: colour[p.uav_id], weight: 3, opacity: 0.9}})
      .bindPopup(table(timed([["UAV", esc(p.uav_id)], ["Load", num(p.load, 2) + " / " + num(p.capacity, 2)],
                              ["Distance", num(p.distance_km, 2) + " km of " + num(p.range_km, 1)],
                              ["Prize", num(p.prize, 2)], ["Targets", esc(p.targets.length)]], p,
                             [["Take-off", hms, "takeoff"], ["Landing", hms, "landing"],
                              ["Airborne", function (v) { return num(v, 1) + " min"; }, "airborne_min"],
                              ["Value", function (v) { return num(v, 2); }, "value"]])))
      .addTo(all);
    drawn.routes += 1;
  });
  targets.forEach(function (f) {
    var p = f.properties || {}, xy = f.geometry.coordinates, served = !!p.served;
    var by = served ? esc(p.uav_id) : "unserved" + (p.reason ? " (" + esc(p.reason) + ")" : "");
    L.circleMarker([xy[1], xy[0]], {radius: 5, weight: 1.5, color: served ? "#222" : "#777",
                                    fillColor: served ? colour[p.uav_id] || "#222" : "#fff", fillOpacity: 1})
      .bindPopup(table(timed([["Target", esc(p.target_id)], ["Prize", num(p.prize, 2)],
                              ["Demand", num(p.demand, 2)], ["Served by", by]], p,
                             [["ETA", hms, "eta"], ["Service from", hms, "service_start"],
                              ["Value", function (v) { return num(v, 2); }, "value"],
                              ["Window opens", hms, "earliest"], ["Window closes", hms, "latest"]])))
      .addTo(all);
    drawn.targets += 1;
  });
  Object.keys(bases).forEach(function (key) {
    var xy = key.split(",").map(Number);
    L.marker([xy[1], xy[0]], {icon: L.divIcon({className: "", iconSize: [12, 12],
      html: '<div style="width:12px;height:12px;background:#111;border:2px solid #fff"></div>'})})
      .bindPopup(table([["Base", esc(bases[key] || "base")], ["lon, lat", xy[0].toFixed(5) + ", " + xy[1].toFixed(5)]]))
      .addTo(all);
  });
  if (all.getLayers().length) map.fitBounds(all.getBounds().pad(0.05)); else map.setView([0, 0], 2);
  var legend = L.control({position: "topright"});
  legend.onAdd = function () {
    var div = L.DomUtil.create("div", "legend");
    div.innerHTML = routes.map(function (f) {
      return '<i style="background:' + colour[f.properties.uav_id] + '"></i>' + esc(f.properties.uav_id);
    }).concat(['<i style="background:#fff;border:1.5px solid #777;border-radius:50%"></i>unserved target',
               '<i style="background:#111"></i>base',
               '<i style="background:rgba(231,76,60,.35);border:1px dashed #c0392b"></i>no-fly zone']).join("<br>");
    return div;
  };
  legend.addTo(map);
  drawn.downloads = 0;
  if (opts.downloads) {
    var menu = L.control({position: "bottomleft"});
    menu.onAdd = function () {
      var div = L.DomUtil.create("div", "legend downloads");
      function links(items, uav) {
        return items.map(function (item) {
          drawn.downloads += 1;
          return '<a href="' + esc(item[1]) + '" download data-format="' + esc(item[0]) + '"' +
            (uav === null ? "" : ' data-uav="' + esc(uav) + '"') + ">" + esc(item[0]) + "</a>";
        }).join("");
      }
      var rows = Object.keys(opts.downloads.uavs || {}).map(function (uav) {
        return "<b>" + esc(uav) + "</b> " + links(opts.downloads.uavs[uav], uav);
      });
      rows.push("<b>All routes</b> " + links(opts.downloads.mission || [], null));
      div.innerHTML = "<b>Download</b><br>" + rows.join("<br>");
      L.DomEvent.disableClickPropagation(div);
      return div;
    };
    menu.addTo(map);
  }
  window.uavplanMap = drawn;
  document.body.dataset.routes = drawn.routes;
  document.body.dataset.targets = drawn.targets;
  document.body.dataset.zones = drawn.zones;
  document.body.dataset.downloads = drawn.downloads;
  document.body.dataset.ready = "1";
})();
"""
