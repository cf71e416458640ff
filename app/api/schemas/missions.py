"""A mission as the client sends it: the body of ``POST /plan`` and of ``POST /missions/{id}/replan``."""

from __future__ import annotations

import itertools
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.config import JsonDict

from app.api.schemas.common import (
    _STRICT,
    MAX_AMOUNT,
    MAX_CURVE_POINTS,
    MAX_FLIGHT_ALT_M,
    MAX_MARGIN_M,
    MAX_MISSION_MIN,
    MAX_RANGE_KM,
    MAX_SERVICE_S,
    MAX_SPEED_KMH,
    MAX_WEIGHT,
    MAX_ZONE_VERTICES,
    MAX_ZONES,
    MIN_CAPACITY,
    MIN_RANGE_KM,
    MIN_TIME_BUDGET_S,
    RequestTime,
    Text,
    omittable,
    unicode_json,
)

__all__ = [
    "CurvePoint",
    "FlightSettings",
    "LonLat",
    "MissionCreate",
    "PayloadAction",
    "ReplanCreate",
    "Target",
    "UAVIn",
    "UAVState",
    "Wind",
]


class LonLat(BaseModel):
    """A WGS84 position in degrees."""

    model_config = _STRICT
    lon: float = Field(ge=-180, le=180, description="Longitude, degrees east.", examples=[8.5417])
    lat: float = Field(ge=-90, le=90, description="Latitude, degrees north.", examples=[47.3769])


#: One point of a value curve: [minutes after start_time, fraction of the prize].
CurvePoint = Annotated[list[float], Field(min_length=2, max_length=2)]


class Target(LonLat):
    """A target: where, how much it is worth (prize) and what it needs delivered (demand)."""

    id: Text = Field(min_length=1, max_length=64, description="The client's own id.")
    prize: float = Field(default=1.0, ge=0, le=MAX_AMOUNT, description="Value of serving the target (rescue priority).")
    demand: float = Field(
        default=0.0, ge=0, le=MAX_AMOUNT, description="Payload it needs, in the fleet's capacity unit (e.g. kg)."
    )
    service_s: float | None = Field(
        default=None,
        ge=0,
        le=MAX_SERVICE_S,
        description="Seconds to hover over the target (a drop): on a timed mission the plan counts it (it delays "
        "the later stops and counts against the endurance); the flight exports hold it (a NAV_LOITER_TIME).",
    )
    earliest: RequestTime | None = omittable(
        "Service starts no earlier (RFC 3339): a UAV arriving before waits, airborne. Before "
        "start_time: open from the start. Within MAX_MISSION_DAYS (7) of start_time."
    )
    latest: RequestTime | None = omittable(
        "Service starts no later (RFC 3339); not before earliest, nor before start_time; within "
        "MAX_MISSION_DAYS of it. A target no UAV can reach in time is unserved (too_late)."
    )
    value_half_life_min: float | None = omittable(
        "The prize halves every this many minutes after start_time: the plan collects "
        "prize x 0.5 ** (t / h), t the start of service.",
        gt=0,
        le=MAX_MISSION_MIN,
    )
    value_curve: list[CurvePoint] | None = omittable(
        "[[minutes after start_time, fraction of the prize], ...]: minutes >= 0 and increasing, "
        "fractions in [0, 1] and non-increasing, linear between points, flat outside them (e.g. avalanche "
        "survival: [[0, 1], [15, 0.92], [18, 0.9], [35, 0.3], [90, 0.27], [130, 0.03]]). Not with "
        "value_half_life_min.",
        min_length=1,
        max_length=MAX_CURVE_POINTS,
    )

    @field_validator("latest")
    @classmethod
    def _latest_after_earliest(cls, latest: datetime | None, info: ValidationInfo) -> datetime | None:
        earliest = info.data.get("earliest")
        if latest is not None and earliest is not None and latest < earliest:
            raise ValueError("latest is before earliest")
        return latest

    @field_validator("value_curve")
    @classmethod
    def _curve_falls(cls, curve: list[list[float]] | None, info: ValidationInfo) -> list | None:
        if curve is None:
            return None
        if info.data.get("value_half_life_min") is not None:
            raise ValueError("give value_half_life_min or value_curve, not both")
        minutes = [t for t, _ in curve]
        fractions = [f for _, f in curve]
        if any(t < 0 or t > MAX_MISSION_MIN for t in minutes) or any(b <= a for a, b in itertools.pairwise(minutes)):
            raise ValueError(f"the minutes must be increasing, from 0 to {MAX_MISSION_MIN:g}")
        if any(not 0 <= f <= 1 for f in fractions):
            raise ValueError("every fraction must lie in [0, 1]")
        if any(b > a for a, b in itertools.pairwise(fractions)):
            raise ValueError("the fractions must not rise (a value only decays)")
        return curve

    @property
    def timed(self) -> bool:
        """Whether it gives a window or a value that decays."""
        return any(getattr(self, name) is not None for name in _TARGET_TIME_FIELDS)


#: A target's time fields (left out of its JSON when not given).
_TARGET_TIME_FIELDS = ("earliest", "latest", "value_half_life_min", "value_curve")


#: What a UAV does at a delivery (a target with a demand): release its gripper, lower the payload by
#: winch, or only hover at the drop altitude.
PayloadAction = Literal["gripper", "winch", "hover"]


class FlightSettings(BaseModel):
    """How the flight exports (QGroundControl .plan, .waypoints, KML) fly a route: altitudes above the
    take-off point (m) and the payload action. A field left out takes the UAV's, then the mission's,
    then the service's default (FLIGHT_*); every altitude is at most FLIGHT_CEILING_M (120 m by
    default), take-off and drop altitudes at most the cruise altitude (a 422 otherwise)."""

    model_config = _STRICT
    cruise_alt_m: float | None = Field(
        default=None, gt=0, le=MAX_FLIGHT_ALT_M, description="Altitude of the legs, m above the take-off point."
    )
    takeoff_alt_m: float | None = Field(
        default=None, gt=0, le=MAX_FLIGHT_ALT_M, description="Altitude NAV_TAKEOFF climbs to, m."
    )
    drop_alt_m: float | None = Field(
        default=None, gt=0, le=MAX_FLIGHT_ALT_M, description="Altitude of a delivery over its target, m."
    )
    payload_action: PayloadAction | None = Field(default=None, description="gripper, winch or hover.")


class UAVIn(BaseModel):
    """One UAV: payload capacity, flight range on the ground, and its bases (default: the depot)."""

    model_config = _STRICT
    id: Text = Field(min_length=1, max_length=64, description="The client's own id.")
    capacity: float = Field(
        ge=MIN_CAPACITY, le=MAX_AMOUNT, description="Payload capacity, same unit as demand.", examples=[18.0]
    )
    range_km: float = Field(
        ge=MIN_RANGE_KM,
        le=MAX_RANGE_KM,
        description="Longest route it may fly, km measured geodesically (WGS84); at most the Earth's circumference.",
        examples=[40.0],
    )
    start: LonLat | None = Field(default=None, description="Start base; default the depot.")
    end: LonLat | None = Field(default=None, description="End base; default the depot.")
    speed_kmh: float | None = Field(
        default=None,
        gt=0,
        le=MAX_SPEED_KMH,
        description="Cruise airspeed, km/h: on a timed mission every leg is timed with it (over the ground, in the "
        "wind), and required there (a 422 without it); the flight exports command it (a DO_CHANGE_SPEED).",
    )
    endurance_min: float | None = omittable(
        "Longest airborne time, minutes, take-off to landing, hovering and waiting included (beside "
        "range_km); makes the mission timed.",
        gt=0,
        le=MAX_MISSION_MIN,
    )
    ready_at: RequestTime | None = omittable(
        "Earliest take-off (RFC 3339), not before start_time; default start_time (a replan sets its now)."
    )
    land_by: RequestTime | None = omittable(
        "Latest landing (RFC 3339): nightfall, the base closing; a replan sets now + the endurance left."
    )
    flight: FlightSettings | None = Field(default=None, description="This UAV's flight settings over the mission's.")

    @field_validator("land_by")
    @classmethod
    def _lands_after_ready(cls, land_by: datetime | None, info: ValidationInfo) -> datetime | None:
        ready = info.data.get("ready_at")
        if land_by is not None and ready is not None and land_by < ready:
            raise ValueError("land_by is before ready_at")
        return land_by

    @property
    def timed(self) -> bool:
        """Whether it gives an endurance, a ready time or a latest landing."""
        return any(getattr(self, name) is not None for name in _UAV_TIME_FIELDS)


#: A UAV's time fields (left out of its JSON when not given; ``speed_kmh`` is older: it stays).
_UAV_TIME_FIELDS = ("endurance_min", "ready_at", "land_by")


class Wind(BaseModel):
    """A constant wind over the mission: how fast, and where it blows from (as a weather report)."""

    model_config = _STRICT
    speed_kmh: float = Field(ge=0, le=MAX_SPEED_KMH, description="Wind speed, km/h.", examples=[40.0])
    from_deg: float = Field(
        ge=0,
        le=360,
        description="Where it blows from, degrees clockwise from north (270: a west wind).",
        examples=[270.0],
    )


def _unique_ids(items: list, what: str) -> list:
    seen: set[str] = set()
    for item in items:
        if item.id in seen:
            raise ValueError(f"duplicate {what} id '{item.id}'")
        seen.add(item.id)
    return items


_EXAMPLE: JsonDict = {
    "depot": {"lon": 8.5417, "lat": 47.3769},
    "targets": [
        {"id": "T1", "lon": 8.55, "lat": 47.38, "prize": 1.0, "demand": 0.8},
        {"id": "T2", "lon": 8.53, "lat": 47.37, "prize": 2.0, "demand": 1.5},
    ],
    "fleet": [{"id": "UAV-1", "capacity": 18.0, "range_km": 40.0}],
    "time_budget_s": 2,
}


class MissionCreate(BaseModel):
    """The body of POST /plan."""

    model_config = ConfigDict(**_STRICT, json_schema_extra={"examples": [_EXAMPLE]})
    depot: LonLat
    targets: list[Target] = Field(description="Targets; ids unique (at most MAX_TARGETS).")
    fleet: list[UAVIn] = Field(min_length=1, description="UAVs; ids unique; at least one (at most MAX_UAVS).")
    time_budget_s: float = Field(
        ge=MIN_TIME_BUDGET_S,
        description="Seconds the whole request may take (planner gets less); at least 0.1, at most MAX_TIME_BUDGET_S.",
    )
    planner: Text | None = Field(
        default=None, max_length=200, description="Planner name; default: the best for the size."
    )
    alpha: float = Field(default=0.01, ge=0, le=MAX_WEIGHT, description="Objective weight of distance, per km.")
    beta: float = Field(default=0.1, ge=0, le=MAX_WEIGHT, description="Objective weight of the load-balance variance.")
    no_fly_zones: list[dict[str, Any]] = Field(
        default_factory=list,
        max_length=MAX_ZONES,
        description="No-fly zones: GeoJSON Polygon / MultiPolygon geometries, Features or FeatureCollections "
        "(WGS84 [lon, lat]); routes fly around them, targets inside are unserved (in_no_fly_zone), a base "
        f"inside is a 422. At most {MAX_ZONES} polygons and {MAX_ZONE_VERTICES} vertices in all, with "
        "no_fly_zones_ed269: FeatureCollections and MultiPolygons are flattened, each part counting as one "
        "polygon. A zone the planner cannot honour is a 422, never dropped: one past 85 degrees of latitude, "
        "wider than 180 degrees of longitude (cut a zone at the antimeridian) or over 250,000 km2.",
    )
    no_fly_zones_ed269: dict[str, Any] | list[dict[str, Any]] | None = Field(
        default=None,
        description="No-fly zones as an EUROCAE ED-269 UASZoneVersion document (or a list of UASZone objects); "
        "PROHIBITED, REQ_AUTHORISATION and CONDITIONAL zones count (docs/airspace.md).",
    )
    no_fly_margin_m: float = Field(
        default=50.0, ge=0, le=MAX_MARGIN_M, description="Clearance kept from every no-fly zone, metres."
    )
    flight: FlightSettings | None = Field(
        default=None, description="Flight settings of the exports (.plan, .waypoints, KML); default the service's."
    )
    callback_url: Text | None = Field(
        default=None,
        min_length=1,
        max_length=2000,
        description="Where the finished mission is POSTed (signed; host on WEBHOOK_ALLOWED_HOSTS).",
    )
    start_time: RequestTime | None = omittable(
        "The mission's clock (RFC 3339): windows, value curves and half-lives count from it. Default: "
        "when the mission is accepted (its created_at). Giving it, wind or any time field of a UAV "
        "(endurance_min, ready_at, land_by) or a target (earliest, latest, value_half_life_min, value_curve) "
        "makes the mission timed: every UAV needs speed_kmh, and the result carries ETAs."
    )
    wind: Wind | None = omittable("A constant wind; every UAV's speed_kmh must exceed its speed.")

    @property
    def timed(self) -> bool:
        """Whether the mission has time: any of its time fields is given (speed_kmh and service_s alone,
        which the flight exports read, are not)."""
        return (
            self.start_time is not None
            or self.wind is not None
            or any(uav.timed for uav in self.fleet)
            or any(target.timed for target in self.targets)
        )

    @field_validator("targets")
    @classmethod
    def _targets_unique(cls, targets: list[Target]) -> list[Target]:
        return _unique_ids(targets, "target")

    @field_validator("no_fly_zones", "no_fly_zones_ed269", mode="before")
    @classmethod
    def _zones_unicode(cls, value: object, info: ValidationInfo) -> object:
        return unicode_json(value, info.field_name or "zones")

    @field_validator("no_fly_zones")
    @classmethod
    def _zones_readable(cls, zones: list[dict[str, Any]]) -> list[dict[str, Any]]:
        from app.geo.zones import check_zone_items

        check_zone_items(zones, MAX_ZONES, MAX_ZONE_VERTICES)
        return zones

    @field_validator("no_fly_zones_ed269")
    @classmethod
    def _ed269_readable(cls, document: dict | list | None) -> dict | list | None:
        from app.geo.zones import check_ed269

        if document is not None:
            check_ed269(document, MAX_ZONES, MAX_ZONE_VERTICES)
        return document

    @field_validator("fleet")
    @classmethod
    def _fleet_unique(cls, fleet: list[UAVIn]) -> list[UAVIn]:
        return _unique_ids(fleet, "UAV")

    @model_validator(mode="after")
    def _zones_within_limits(self) -> MissionCreate:
        """The zone limits hold over both zone fields together (each is checked alone first)."""
        if self.no_fly_zones and self.no_fly_zones_ed269 is not None:
            from app.geo.zones import check_limits, read_zones

            zones = read_zones(self.no_fly_zones, self.no_fly_zones_ed269)
            check_limits(zones, MAX_ZONES, MAX_ZONE_VERTICES, "no_fly_zones + no_fly_zones_ed269")
        return self

    def bases(self) -> list[tuple[LonLat, LonLat]]:
        """Each UAV's start and end base, in fleet order: its own, else the depot."""
        return [(uav.start or self.depot, uav.end or self.depot) for uav in self.fleet]


class UAVState(BaseModel):
    """Where one UAV of the parent mission is now, and what it has left."""

    model_config = _STRICT
    id: Text = Field(min_length=1, max_length=64, description="The UAV's id in the parent mission.")
    position: LonLat = Field(description="Where it is now: its new route starts here.")
    range_left_km: float = Field(
        ge=MIN_RANGE_KM, le=MAX_RANGE_KM, description="Range it has left, km (geodesic), back to its end base."
    )
    payload_left: float = Field(
        ge=MIN_CAPACITY, le=MAX_AMOUNT, description="Payload it can still deliver, in the capacity unit."
    )
    endurance_left_min: float | None = Field(
        default=None,
        gt=0,
        le=MAX_MISSION_MIN,
        description="Airborne minutes it has left (from now); required when the parent UAV has an endurance_min.",
    )


class ReplanCreate(BaseModel):
    """The body of POST /missions/{id}/replan: the fleet's state now and what changed.

    Every UAV of the parent mission appears in ``uavs`` or in ``dropped``, exactly once.
    """

    model_config = _STRICT
    uavs: list[UAVState] = Field(description="The UAVs still flying, with their state.")
    dropped: list[Text] = Field(default_factory=list, description="Ids of the UAVs that dropped out.")
    served: list[Text] = Field(default_factory=list, description="Ids of the parent's targets already served.")
    new_targets: list[Target] = Field(default_factory=list, description="Targets to add (ids new to the mission).")
    time_budget_s: float | None = Field(
        default=None, ge=MIN_TIME_BUDGET_S, description="Seconds the replan may take; default the parent's."
    )
    now: RequestTime | None = Field(
        default=None,
        description="The time the state is from (RFC 3339): the UAVs take off (or fly on) from now; windows and "
        "value curves keep the parent's start_time. Required when the parent or the new state is timed.",
    )

    @field_validator("uavs")
    @classmethod
    def _uavs_unique(cls, uavs: list[UAVState]) -> list[UAVState]:
        return _unique_ids(uavs, "UAV")
