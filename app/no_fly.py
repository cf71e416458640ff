"""A mission's no-fly zones: read from its request, placed in its planning frame, asked about its points.

The glue between :class:`app.schemas.MissionCreate` and :mod:`app.airspace_io`: the route handler
asks :func:`base_errors` (a base in a zone is a 422), the worker builds a :class:`MissionAirspace`
once per mission (:func:`mission_airspace`) for the distances, the unserved reasons and the
flown polylines, and the GeoJSON adds :func:`mission_zones` as features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.airspace import Airspace
from models.problem import Instance

from .airspace_io import (
    Zone,
    airspace_in_frame,
    flown_lonlat,
    obstacle_dist_matrix,
    zone_ids_of,
    zones_from_ed269,
    zones_from_geojson,
)
from .geo import Frame, make_frame
from .schemas import MissionCreate

__all__ = ["AirspaceLimits", "MissionAirspace", "base_errors", "mission_airspace", "mission_frame", "mission_zones"]


@dataclass(frozen=True)
class AirspaceLimits:
    """What preparing a mission's zones may cost: a ``share`` of its time budget (at least ``min_s``),
    ``max_mb`` MiB of distance arrays, ``max_corners`` routing corners (settings AIRSPACE_SHARE,
    AIRSPACE_MAX_MB, AIRSPACE_MAX_CORNERS; :class:`models.airspace.Airspace`)."""

    share: float = 0.5
    max_mb: float = 4096.0
    max_corners: int = 1500
    #: The least time the zones get whatever the budget (seconds): a short budget never fails a
    #: mission whose few zones take tens of milliseconds.
    min_s: float = 1.0

    def seconds(self, budget_s: float) -> float:
        """Seconds the zones of a mission of ``budget_s`` may take: ``share`` of it, at least ``min_s``."""
        return max(self.share * budget_s, self.min_s)

    @classmethod
    def of(cls, settings) -> AirspaceLimits:
        """The limits of the service's :class:`app.config.Settings`."""
        return cls(settings.airspace_share, settings.airspace_max_mb, settings.airspace_max_corners)


def mission_zones(request: MissionCreate) -> list[Zone]:
    """The request's no-fly zones: ``no_fly_zones`` first, then those of ``no_fly_zones_ed269``."""
    zones = zones_from_geojson(request.no_fly_zones)
    if request.no_fly_zones_ed269 is not None:
        zones += zones_from_geojson(zones_from_ed269(request.no_fly_zones_ed269))
    return zones


def _bases(request: MissionCreate) -> dict[tuple, tuple[str, np.ndarray]]:
    """Every base by its place in the body: (loc) -> (label, [lon, lat])."""
    bases: dict[tuple, tuple[str, np.ndarray]] = {("body", "depot"): ("depot", _xy(request.depot))}
    for k, uav in enumerate(request.fleet):
        for side in ("start", "end"):
            point = getattr(uav, side)
            if point is not None:
                bases["body", "fleet", k, side] = (f"{uav.id} {side}", _xy(point))
    return bases


def _xy(point) -> np.ndarray:
    return np.array([point.lon, point.lat], dtype=float)


def mission_frame(request: MissionCreate) -> Frame:
    """The planning frame of :func:`app.planning.plan_mission`: over the depot, targets and bases."""
    points = [_xy(request.depot), *(_xy(t) for t in request.targets)]
    points += [_xy(start) for start, _ in request.bases()]
    points += [_xy(end) for _, end in request.bases()]
    return make_frame(np.array(points))


def base_errors(request: MissionCreate) -> list[tuple[tuple, str]]:
    """(loc, message) for every base (depot, a UAV's start or end) inside a no-fly zone, margin included."""
    zones = mission_zones(request)
    if not zones:
        return []
    frame = mission_frame(request)
    airspace = airspace_in_frame(zones, frame, request.no_fly_margin_m)
    bases = _bases(request)
    found = zone_ids_of(airspace, frame, zones, np.array([xy for _, xy in bases.values()]))
    return [
        (loc, f"base {label} lies in no-fly zone {zone_id!r} (margin {request.no_fly_margin_m:g} m included)")
        for (loc, (label, _)), zone_id in zip(bases.items(), found, strict=True)
        if zone_id is not None
    ]


@dataclass(frozen=True)
class MissionAirspace:
    """A mission's zones in its planning frame."""

    zones: list[Zone]
    frame: Frame
    airspace: Airspace

    def target_zones(self, targets: np.ndarray) -> list[str | None]:
        """Per target ([lon, lat], (N, 2)): the zone it lies in (margin included), or None."""
        if len(targets) == 0:
            return []
        return zone_ids_of(self.airspace, self.frame, self.zones, targets)

    def dist_matrix(self, instance: Instance, deadline: float | None = None) -> np.ndarray:
        """``Instance.dist_matrix``: obstacle-avoiding distances over the instance's points; raises
        :class:`models.airspace.AirspaceTooComplex` past ``deadline`` (``time.monotonic()``)."""
        return obstacle_dist_matrix(self.airspace, instance, deadline)

    def flown(self, stops: np.ndarray) -> np.ndarray:
        """The polyline flown through ``stops`` ([lon, lat], (S, 2)) around the zones, degrees."""
        return flown_lonlat(self.airspace, self.frame, stops)


def mission_airspace(
    request: MissionCreate, frame: Frame, limits: AirspaceLimits | None = None
) -> MissionAirspace | None:
    """The request's zones in ``frame``, buffered by its margin, within ``limits``; None when it has none."""
    zones = mission_zones(request)
    if not zones:
        return None
    limits = limits or AirspaceLimits()
    airspace = airspace_in_frame(
        zones, frame, request.no_fly_margin_m, max_corners=limits.max_corners, max_bytes=limits.max_mb * 2**20
    )
    return MissionAirspace(zones, frame, airspace)
