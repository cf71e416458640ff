"""A mission's routes as an RFC 7946 FeatureCollection ([lon, lat], no ``crs``), built with shapely."""

from __future__ import annotations

from shapely.geometry import LineString, Point, mapping

from .schemas import MissionCreate

__all__ = ["GEOJSON_MEDIA_TYPE", "routes_geojson"]

GEOJSON_MEDIA_TYPE = "application/geo+json"


def _xy(p) -> tuple[float, float]:
    return (p.lon, p.lat)


def routes_geojson(request: MissionCreate, summary: dict) -> dict:
    """One LineString per UAV (start base -> its targets -> end base) and one Point per target."""
    targets = {t.id: t for t in request.targets}
    flown_by: dict[str, str] = {}
    features = []
    for uav, fig in zip(request.fleet, summary["uavs"], strict=True):
        start, end = uav.start or request.depot, uav.end or request.depot
        line = LineString([_xy(start), *(_xy(targets[i]) for i in fig["targets"]), _xy(end)])
        flown_by.update(dict.fromkeys(fig["targets"], uav.id))
        properties = {k: fig[k] for k in ("uav_id", "distance_km", "load", "prize", "capacity", "range_km", "usage")}
        features.append(
            {
                "type": "Feature",
                "geometry": _plain(mapping(line)),
                "properties": {**properties, "targets": fig["targets"]},
            }
        )
    for target in request.targets:
        uav_id = flown_by.get(target.id)
        properties = {
            "target_id": target.id,
            "served": uav_id is not None,
            "uav_id": uav_id,
            "prize": target.prize,
            "demand": target.demand,
        }
        features.append({"type": "Feature", "geometry": _plain(mapping(Point(_xy(target)))), "properties": properties})
    return {"type": "FeatureCollection", "features": features}


def _plain(geometry: dict) -> dict:
    """shapely's mapping() with tuples turned into JSON arrays."""
    coords = geometry["coordinates"]
    if geometry["type"] == "Point":
        return {"type": "Point", "coordinates": list(coords)}
    return {"type": geometry["type"], "coordinates": [list(c) for c in coords]}
