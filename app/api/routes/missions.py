"""POST /plan, GET /missions, GET /missions/{id}, GET /missions/{id}/routes.geojson."""

from __future__ import annotations

import json
import time
from typing import Annotated

from fastapi import APIRouter, Header, HTTPException, Query, Request, Response, status
from fastapi.exceptions import RequestValidationError

from ... import crud
from ...geojson import GEOJSON_MEDIA_TYPE, routes_geojson
from ...schemas import MissionCreate, MissionPublic, MissionsPublic
from ..deps import SessionDep, SettingsDep

router = APIRouter(tags=["missions"])

_NOT_FOUND = "Mission not found"


def _public(mission, result, with_request: bool = False) -> MissionPublic:
    return MissionPublic(
        id=mission.id,
        status=mission.status,
        created_at=mission.created_at,
        finished_at=mission.finished_at,
        error=mission.error,
        model_version_id=mission.model_version_id,
        summary=result.summary if result is not None else None,
        request=mission.request if with_request else None,
    )


def _check_limits(body: MissionCreate, settings) -> None:
    """Counts and budget over the configured limits: 422 like any other validation error."""
    from ...planning import served_planners

    errors = []
    if len(body.targets) > settings.max_targets:
        errors.append(
            (("body", "targets"), f"at most {settings.max_targets} targets are allowed, got {len(body.targets)}")
        )
    if len(body.fleet) > settings.max_uavs:
        errors.append((("body", "fleet"), f"at most {settings.max_uavs} UAVs are allowed, got {len(body.fleet)}"))
    if body.time_budget_s > settings.max_time_budget_s:
        errors.append((("body", "time_budget_s"), f"at most {settings.max_time_budget_s:g} s is allowed"))
    if body.planner is not None and body.planner not in served_planners():
        known = ", ".join(served_planners())
        errors.append((("body", "planner"), f"unknown planner '{body.planner}' (known: {known})"))
    if errors:
        raise RequestValidationError(
            [{"type": "value_error", "loc": loc, "msg": msg, "input": None} for loc, msg in errors]
        )


@router.post(
    "/plan",
    status_code=status.HTTP_201_CREATED,
    response_model=MissionPublic,
    responses={
        200: {"description": "Idempotent retry: the mission first created with this key, finished"},
        202: {"description": "Accepted (?wait=false, or not finished within time_budget_s + grace)"},
        409: {"description": "Idempotency-Key reused with a different body"},
        422: {"description": "Invalid request: the field and the reason"},
    },
)
def plan(
    body: MissionCreate,
    request: Request,
    response: Response,
    session: SessionDep,
    settings: SettingsDep,
    wait: Annotated[bool, Query(description="Wait for the plan (201), or answer 202 at once.")] = True,
    idempotency_key: Annotated[str | None, Header(max_length=255)] = None,
) -> MissionPublic:
    """Plan a mission. Waits up to ``time_budget_s`` + ``WAIT_GRACE_S`` for the plan (201), else 202."""
    deadline = time.monotonic() + body.time_budget_s + settings.wait_grace_s
    _check_limits(body, settings)
    try:
        mission, created = crud.submit_mission(session, body, idempotency_key)
    except crud.IdempotencyConflict:
        raise HTTPException(status.HTTP_409_CONFLICT, "Idempotency-Key was used with a different request") from None
    found = (mission, None)
    while wait and time.monotonic() < deadline:
        found = crud.get_mission(session, mission.id)
        if found[0].status in ("done", "failed"):
            break
        time.sleep(0.05)
    else:
        found = crud.get_mission(session, mission.id)
    mission, result = found
    if mission.status in ("done", "failed"):
        response.status_code = status.HTTP_201_CREATED if created else status.HTTP_200_OK
    else:
        response.status_code = status.HTTP_202_ACCEPTED
    response.headers["Location"] = str(request.url_for("read_mission", mission_id=mission.id))
    return _public(mission, result)


@router.get("/missions", response_model=MissionsPublic)
def read_missions(
    session: SessionDep,
    skip: Annotated[int, Query(ge=0)] = 0,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
) -> MissionsPublic:
    """Missions, newest first."""
    rows, count = crud.list_missions(session, skip, limit)
    return MissionsPublic(data=[_public(m, r) for m, r in rows], count=count)


@router.get("/missions/{mission_id}", response_model=MissionPublic, responses={404: {"description": _NOT_FOUND}})
def read_mission(mission_id: str, session: SessionDep) -> MissionPublic:
    """One mission with its request and, once done, its summary."""
    found = crud.get_mission(session, mission_id)
    if found is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, _NOT_FOUND)
    return _public(*found, with_request=True)


@router.get(
    "/missions/{mission_id}/routes.geojson",
    response_class=Response,
    responses={
        200: {"content": {GEOJSON_MEDIA_TYPE: {}}, "description": "RFC 7946 FeatureCollection"},
        404: {"description": _NOT_FOUND},
        409: {"description": "Mission not finished"},
    },
)
def read_routes(mission_id: str, session: SessionDep) -> Response:
    """Per-UAV LineStrings and per-target Points, WGS84 [lon, lat]."""
    found = crud.get_mission(session, mission_id)
    if found is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, _NOT_FOUND)
    mission, result = found
    if result is None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Mission is {mission.status}, not done")
    collection = routes_geojson(MissionCreate.model_validate(mission.request), result.summary)
    return Response(json.dumps(collection), media_type=GEOJSON_MEDIA_TYPE)
