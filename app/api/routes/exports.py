"""Flight exports of a done mission: per UAV ``mission.plan`` and ``mission.waypoints``, and the
mission's ``routes.kml`` and ``routes.gpx`` (:mod:`app.export`).

Each answers the mission's owner (bearer key), or anyone with a valid share token of the mission
(``?token=``, as the map page, whose download menu links here), with 404 for another client's
mission or a UAV not in it, and 409 while the mission is not done or for a UAV that flies no route.
A replanned mission's UAVs (``parent_id`` set) are airborne at their reported positions: their
missions start with a waypoint there, not a take-off.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, HTTPException, Path, Request, Response, status
from fastapi.types import DecoratedCallable

from app.api.deps import MissionReader, ReaderDep, SessionDep, SettingsDep
from app.api.routes.missions import _NOT_FOUND, COMMON, MissionId, done_mission
from app.api.schemas import Message
from app.export import (
    FORMATS,
    ExportFormat,
    FlightDefaults,
    FlightError,
    NoRoute,
    mission_export,
    safe_name,
    uav_export,
)

router = APIRouter(tags=["exports"])

__all__ = ["download_links", "router"]

UAVId = Annotated[str, Path(min_length=1, max_length=64, description="The UAV's id in the mission.")]


def _download(path: str, fmt: ExportFormat, what: str) -> Callable[[DecoratedCallable], DecoratedCallable]:
    """The GET route of one export: at ``path``, a file of ``fmt`` (its media type) described as
    ``what``, with the 404 and 409 answers every export shares."""
    return router.get(
        path,
        response_class=Response,
        responses={
            200: {"content": {FORMATS[fmt].media_type: {}}, "description": what},
            404: {"model": Message, "description": f"{_NOT_FOUND} (or the UAV is not in it)"},
            409: {"model": Message, "description": "Mission not finished, or the UAV flies no route"},
            **COMMON,
        },
    )


def _file(text: str, fmt: str, filename: str) -> Response:
    disposition = (
        f"attachment; filename=\"{safe_name(filename)}\"; filename*=UTF-8''{quote(filename, safe='', errors='replace')}"
    )
    return Response(
        text,
        media_type=FORMATS[fmt].media_type,
        headers={"Content-Disposition": disposition, "Cache-Control": "private, no-store"},
    )


def _export_file(
    reader: MissionReader, session, settings, mission_id: str, fmt: ExportFormat, uav_id: str | None = None
) -> Response:
    """A done mission's flight export as a download: one UAV's (``.plan``, ``.waypoints``) or, without
    ``uav_id``, the mission's (KML, GPX). 404 for a mission the caller may not read or a UAV not in
    it, 409 while the mission is not done, for a UAV that flies no route, or settings it cannot fly."""
    client, _ = reader.open(mission_id)
    mission, body, result = done_mission(session, mission_id, client)
    defaults = FlightDefaults.of(settings)
    try:
        if uav_id is None:
            text = mission_export(body, result, fmt, defaults, f"Mission {mission.id}")
        else:
            text = uav_export(body, result, uav_id, fmt, defaults, airborne=mission.parent_id is not None)
    except KeyError:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "UAV not in this mission") from None
    except (NoRoute, FlightError) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    stem = "routes" if uav_id is None else uav_id
    return _file(text, fmt, f"{mission.id}-{stem}{FORMATS[fmt].suffix}")


@_download(
    "/missions/{mission_id}/uavs/{uav_id}/mission.plan", "plan", "The UAV's QGroundControl plan (JSON, fileType Plan)"
)
def read_uav_plan(
    mission_id: MissionId, uav_id: UAVId, reader: ReaderDep, session: SessionDep, settings: SettingsDep
) -> Response:
    """The UAV's mission as a QGroundControl ``.plan``: items with MAVLink command numbers, the home at
    its start base, the no-fly zones as geofence exclusion polygons, rally points at the bases."""
    return _export_file(reader, session, settings, mission_id, "plan", uav_id)


@_download(
    "/missions/{mission_id}/uavs/{uav_id}/mission.waypoints",
    "waypoints",
    "The UAV's mission as a QGC WPL 110 text file",
)
def read_uav_waypoints(
    mission_id: MissionId, uav_id: UAVId, reader: ReaderDep, session: SessionDep, settings: SettingsDep
) -> Response:
    """The UAV's mission as ``QGC WPL 110`` (tab-separated; line 0 the home position)."""
    return _export_file(reader, session, settings, mission_id, "waypoints", uav_id)


@_download("/missions/{mission_id}/routes.kml", "kml", "KML 2.2: a folder per UAV, the zones, the unserved targets")
def read_routes_kml(mission_id: MissionId, reader: ReaderDep, session: SessionDep, settings: SettingsDep) -> Response:
    """Each UAV's route (at its cruise altitude) and numbered stops, the no-fly zones as polygons, and
    the unserved targets apart."""
    return _export_file(reader, session, settings, mission_id, "kml")


@_download("/missions/{mission_id}/routes.gpx", "gpx", "GPX 1.1: a route per UAV that flies")
def read_routes_gpx(mission_id: MissionId, reader: ReaderDep, session: SessionDep, settings: SettingsDep) -> Response:
    """A ``<rte>`` per UAV that flies: its start, detour vertices, targets and end base."""
    return _export_file(reader, session, settings, mission_id, "gpx")


def download_links(request: Request, mission_id: str, uav_ids: list[str], token: str | None) -> dict:
    """The map page's download menu: per UAV its ``.plan`` and ``.waypoints``, for the mission its KML,
    GPX and (for the owner) GeoJSON; URLs with ``token`` when the page was opened with one."""

    def url(name: str, **params: str) -> str:
        found = request.url_for(name, mission_id=mission_id, **params)
        return str(found.include_query_params(token=token) if token is not None else found)

    mission = [["kml", url("read_routes_kml")], ["gpx", url("read_routes_gpx")]]
    if token is None:  # the GeoJSON route takes a bearer key only
        mission.append(["geojson", url("read_routes")])
    return {
        "uavs": {
            uav_id: [
                ["plan", url("read_uav_plan", uav_id=uav_id)],
                ["waypoints", url("read_uav_waypoints", uav_id=uav_id)],
            ]
            for uav_id in uav_ids
        },
        "mission": mission,
    }
