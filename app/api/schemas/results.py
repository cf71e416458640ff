"""A mission as the service answers: its result (routes, ETAs, unserved targets), progress, public view, filter."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
)

from app.api.schemas.common import _STRICT, FilterTime, Name, Status, Timestamp, omittable
from app.api.schemas.missions import MissionCreate

__all__ = [
    "ErrorCode",
    "MissionFilter",
    "MissionProgress",
    "MissionPublic",
    "MissionResult",
    "MissionSummary",
    "MissionsPublic",
    "ModelVersionRef",
    "StopResult",
    "UAVResult",
    "UAVSummary",
    "UnservedReason",
    "UnservedTarget",
]


class StopResult(BaseModel):
    """One stop of a route on a timed mission, flown by the timing rule on the ground legs."""

    model_config = ConfigDict(frozen=True)
    target_id: str
    eta: Timestamp = Field(description="Arrival over the target (RFC 3339).")
    service_start: Timestamp = Field(description="Start of service: the ETA, or later when it waits for the window.")
    value: float = Field(description="The prize collected: prize x the value curve at the start of service.")


class UAVSummary(BaseModel):
    uav_id: str
    targets: list[str] = Field(description="Target ids in visiting order.")
    load: float
    capacity: float
    usage: float = Field(description="load / capacity.")
    distance_km: float = Field(description="Geodesic route length, km.")
    range_km: float
    prize: float
    takeoff: Timestamp | None = omittable("Timed missions: take-off (RFC 3339; an empty route: its ready time).")
    landing: Timestamp | None = omittable("Timed missions: landing (RFC 3339).")
    airborne_min: float | None = omittable("Timed missions: minutes from take-off to landing, waiting included.")
    value: float | None = omittable("Timed missions: the decayed prize its stops collect.")
    stops: list[StopResult] | None = omittable("Timed missions: each stop's ETA and value.")


#: Why a target is unserved: inside a no-fly zone, heavier than every capacity, out of every UAV's
#: reach (there and back within range, and the endurance), no UAV can start its service inside its
#: window even flying straight there (too_late), or left out by the planner.
UnservedReason = Literal["in_no_fly_zone", "too_heavy", "out_of_reach", "too_late", "not_chosen"]


class UnservedTarget(BaseModel):
    target_id: str
    reason: UnservedReason


class ModelVersionRef(BaseModel):
    id: int
    name: str


class MissionSummary(BaseModel):
    objective: float = Field(
        description="prize - alpha * distance_km - beta * balance (timed missions: value in place of prize)."
    )
    prize: float
    distance_km: float
    balance: float = Field(description="Population variance of the UAVs' usage (Eq. (2)).")
    served: int
    num_targets: int
    uavs: Sequence[UAVSummary]
    unserved: list[UnservedTarget]
    planner: str = Field(description="The planner that ran (a learned one without its weights falls back).")
    requested_planner: str | None
    model_version: str | None = Field(
        description="Name of the version recorded as model_version_id: the allocator's for greedy+trans and "
        "mcts+trans[-greedy], the router's for <allocation>+trans, null for classical planners."
    )
    model_versions: dict[str, ModelVersionRef] = Field(
        default_factory=dict, description="Every version the planner used, by kind (allocator, router)."
    )
    timings: dict[str, float]
    start_time: Timestamp | None = omittable(
        "Timed missions: the clock the ETAs, windows and values count from (RFC 3339)."
    )
    value: float | None = omittable(
        "Timed missions: the decayed prize collected (sum of prize x value curve at the start of "
        "service), the first term of the objective there."
    )
    time_repaired: bool | None = omittable(
        "Timed missions: true when the planner plans without time (PlannerSpec.honours_time false) "
        "and its routes were repaired by the timing rule (targets a window or the endurance cannot keep dropped)."
    )


class UAVResult(UAVSummary):
    """A UAV's figures as stored, with the polyline it flies around the no-fly zones (``path``, [lon, lat]
    pairs; None without zones or for an empty route), which only the GeoJSON shows."""

    model_config = ConfigDict(frozen=True)
    path: list[tuple[float, float]] | None = omittable()  # None: no key, as before zones


class MissionResult(MissionSummary):
    """A finished mission's plan, built once by :func:`app.service.planning.plan_mission`, stored as JSON in
    ``plans.summary`` and read back by the API (as its :class:`MissionSummary`) and the GeoJSON.

    The stored JSON has the same keys as before this type existed, so every stored plan reads back.
    """

    model_config = ConfigDict(frozen=True)
    uavs: Sequence[UAVResult]

    @property
    def routes(self) -> dict[str, list[str]]:
        """Target ids in visiting order per UAV id (the ``plans.routes`` column)."""
        return {uav.uav_id: list(uav.targets) for uav in self.uavs}

    @property
    def model_version_id(self) -> int | None:
        """The version recorded on the mission: the first the planner used (None: no learned model)."""
        return next(iter(self.model_versions.values())).id if self.model_versions else None


#: Why a mission failed: ``planner_error`` (the planner or the checks raised), ``gave_up`` (its job
#: lost its lease MAX_ATTEMPTS times: its worker crashed, was killed or hung each time),
#: ``overran_budget`` (still planning OVERRUN_FACTOR x time_budget_s + OVERRUN_SLACK_S after its start).
ErrorCode = Literal["planner_error", "gave_up", "overran_budget", "airspace_too_complex"]


class MissionProgress(BaseModel):
    """Where a running mission is (written at most every second while it runs)."""

    phase: str = Field(description="projection, planning <planner>, the planner's own phase (e.g. round 3), checks.")
    elapsed_s: float = Field(description="Seconds since the worker started it.")
    best_objective: float | None = Field(
        description="The planner's best objective so far, in the planning frame (close to the final objective, "
        "which is measured geodesically); null for planners that do not report one."
    )
    updated_at: Timestamp


class MissionPublic(BaseModel):
    id: str
    status: Status
    created_at: Timestamp
    finished_at: Timestamp | None = None
    error_code: ErrorCode | None = Field(default=None, description="Why it failed (null unless failed).")
    error: str | None = Field(default=None, description="One line saying why it failed (the log has the rest).")
    model_version_id: int | None = Field(
        default=None,
        description="The learned-model version that planned it (the active one at job start): the allocator "
        "version for greedy+trans and mcts+trans[-greedy] (summary.model_versions names the router too), the "
        "router version for <allocation>+trans.",
    )
    parent_id: str | None = Field(default=None, description="The mission this one replans (POST .../replan).")
    callback: dict[str, Any] | None = Field(
        default=None,
        description="The webhook's delivery: state (pending, delivered, failed), attempts (tries begun), "
        "last_status, delivered_at, last_error, next_try_at (while pending and due); null without a callback_url.",
    )
    progress: MissionProgress | None = Field(
        default=None, description="While running (and after): the last progress the worker wrote."
    )
    summary: MissionSummary | None = None
    request: MissionCreate | None = None

    @classmethod
    def of(cls, mission, result: MissionResult | None, with_request: bool = False) -> MissionPublic:
        """A stored mission (``app.db.orm.Mission``) and its plan (None while unfinished)."""
        return cls(
            id=mission.id,
            status=mission.status,
            created_at=mission.created_at,
            finished_at=mission.finished_at,
            error_code=mission.error_code,
            error=mission.error,
            model_version_id=mission.model_version_id,
            parent_id=mission.parent_id,
            callback=mission.callback,
            progress=mission.progress,
            summary=result,
            request=mission.request if with_request else None,
        )


class MissionsPublic(BaseModel):
    data: list[MissionPublic]
    count: int


class MissionFilter(BaseModel):
    """Which stored missions a retraining on ``missions`` uses: finished ones with a plan, all of them by
    default; the most recent ``HOLDOUT_MISSIONS`` of the selection are held out for scoring."""

    model_config = _STRICT
    since: FilterTime | None = Field(default=None, strict=False, description="Created at or after (RFC 3339).")
    until: FilterTime | None = Field(default=None, strict=False, description="Created before (RFC 3339).")
    client: Name | None = Field(default=None, min_length=1, max_length=64, description="Sent with this client's key.")
    min_targets: int | None = Field(default=None, ge=0, description="At least this many targets.")
    max_targets: int | None = Field(default=None, ge=0, description="At most this many targets.")
