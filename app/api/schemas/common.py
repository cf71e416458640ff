"""What every schema shares: the bounds, the time types (RFC 3339 in and out), the text types, plain answers."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PlainSerializer,
    WithJsonSchema,
)
from pydantic_core import PydanticCustomError

__all__ = [
    "MAX_AMOUNT",
    "MAX_CURVE_POINTS",
    "MAX_FLIGHT_ALT_M",
    "MAX_MARGIN_M",
    "MAX_MISSION_DAYS",
    "MAX_MISSION_MIN",
    "MAX_RANGE_KM",
    "MAX_SERVICE_S",
    "MAX_SPEED_KMH",
    "MAX_WEIGHT",
    "MAX_ZONES",
    "MAX_ZONE_VERTICES",
    "MIN_CAPACITY",
    "MIN_RANGE_KM",
    "MIN_TIME_BUDGET_S",
    "FilterTime",
    "Message",
    "Name",
    "Readiness",
    "RequestTime",
    "RunStatus",
    "Status",
    "Text",
    "Timestamp",
    "epoch_time",
    "no_nul",
    "omittable",
    "rfc3339",
    "unicode_json",
]


#: Strict types (no numbers as strings, no booleans as numbers), no NaN or infinity, no unknown fields.
_STRICT = ConfigDict(allow_inf_nan=False, extra="forbid", strict=True)


#: The largest prize, demand and capacity accepted: every value the planners handle exactly.
MAX_AMOUNT = 1e6


#: The smallest capacity accepted (in the demand's unit).
MIN_CAPACITY = 1e-3


#: The Earth's equatorial circumference, km: the longest range that means anything.
MAX_RANGE_KM = 40075.017


#: The shortest range accepted, km (1 m).
MIN_RANGE_KM = 1e-3


#: The shortest time budget accepted, seconds.
MIN_TIME_BUDGET_S = 0.1


#: The largest objective weight accepted (alpha per km, beta).
MAX_WEIGHT = 1e3


#: The most no-fly zones (GeoJSON items plus ED-269 UASZones) one mission may carry.
MAX_ZONES = 200


#: The most zone vertices one mission may carry (the visibility graph grows with them).
MAX_ZONE_VERTICES = 20_000


#: The largest clearance kept from a no-fly zone, metres.
MAX_MARGIN_M = 5000.0


#: The highest altitude a flight setting may name, m; the service's FLIGHT_CEILING_M (120 m) is the bound in force.
MAX_FLIGHT_ALT_M = 10_000.0


#: The fastest UAV speed accepted, km/h.
MAX_SPEED_KMH = 1000.0


#: The longest service time at a target accepted, seconds (a day).
MAX_SERVICE_S = 86_400.0


#: How far from ``start_time`` a mission's times may lie (windows, ``ready_at``, ``land_by``, a
#: replan's ``now``), days; and the longest endurance accepted is as long.
MAX_MISSION_DAYS = 7


#: The longest endurance and value half-life accepted, minutes (``MAX_MISSION_DAYS``).
MAX_MISSION_MIN = MAX_MISSION_DAYS * 24 * 60.0


#: The most points of one target's value curve.
MAX_CURVE_POINTS = 100


Status = Literal["queued", "running", "done", "failed"]


#: A training run can also be cancelled (DELETE /admin/training-runs/{id}).
RunStatus = Literal["queued", "running", "done", "failed", "cancelled"]


def epoch_time(seconds: float) -> datetime:
    """Epoch seconds (as stored) as an aware UTC datetime (as a :data:`Timestamp` holds it)."""
    return datetime.fromtimestamp(seconds, UTC)


def _from_epoch(value: object) -> object:
    """Stored times are epoch seconds (floats): read them as aware UTC datetimes."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return epoch_time(value)
    return value


def rfc3339(value: datetime) -> str:
    """``2026-12-16T04:02:13.123456Z``: RFC 3339, UTC, fixed width (sorts as it reads)."""
    return value.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


#: A time in the API: RFC 3339 in UTC with a ``Z`` (stored as epoch seconds).
Timestamp = Annotated[
    datetime,
    BeforeValidator(_from_epoch),
    PlainSerializer(rfc3339, return_type=str),
    WithJsonSchema({"type": "string", "format": "date-time", "examples": ["2026-12-16T04:02:13.123456Z"]}),
]


def _rfc3339_string(value: object) -> object:
    """A time of a request is an RFC 3339 string with its offset (``Z`` or ``+01:00``), never a
    number, and no local time without an offset (which instant would it be?)."""
    if isinstance(value, datetime):  # a request built in Python (the replan) or read back
        return value
    if not isinstance(value, str):
        raise PydanticCustomError("rfc3339", "must be an RFC 3339 date-time string, e.g. 2026-12-17T14:20:00Z")
    text = value.strip()
    if not (text.endswith(("Z", "z")) or (len(text) > 6 and text[-6] in "+-" and text[-3] == ":")):
        raise PydanticCustomError("rfc3339", "must be an RFC 3339 date-time with its offset (Z or +hh:mm)")
    return value


#: A time of a mission request (``start_time``, windows, ``ready_at``, ``land_by``, a replan's
#: ``now``): RFC 3339 with an offset; served back in UTC as :data:`Timestamp`.
RequestTime = Annotated[
    datetime,
    BeforeValidator(_rfc3339_string),
    PlainSerializer(rfc3339, return_type=str),
    WithJsonSchema({"type": "string", "format": "date-time", "examples": ["2026-12-17T14:20:00Z"]}),
    Field(strict=False),
]


def _unset(value: object) -> bool:
    """Whether a field is left out of the JSON: an optional field of time (or a zone's path) not given,
    so that a request or result without them serialises (and hashes) as before they existed."""
    return value is None


def omittable(
    description: str | None = None,
    *,
    gt: float | None = None,
    le: float | None = None,
    min_length: int | None = None,
    max_length: int | None = None,
) -> Any:
    """An optional field (default None) that is left out of the JSON when not given (:func:`_unset`):
    the time fields of a request and a result, added after their first stored JSON. ``gt``, ``le``,
    ``min_length`` and ``max_length`` bound it as in :func:`pydantic.Field` (None: no bound). Typed
    ``Any`` as :func:`pydantic.Field` is, so that the field keeps its own annotation."""
    return Field(
        default=None,
        exclude_if=_unset,
        description=description,
        gt=gt,
        le=le,
        min_length=min_length,
        max_length=max_length,
    )


def _lone_surrogate(text: str) -> int | None:
    """The index of the first lone UTF-16 surrogate in ``text`` (a JSON escape such as ``"\\ud800"``
    decodes to one), None when ``text`` is valid Unicode, as UTF-8 and both databases need."""
    if text.isascii():
        return None
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        return exc.start
    return None


def _not_unicode(text: str, at: int, path: str | None = None) -> PydanticCustomError:
    what = "String should" if path is None else "{path}: a string should"  # path: inside a free-form field
    context = {"code": f"{ord(text[at]):04X}", "at": at} | ({} if path is None else {"path": path})
    return PydanticCustomError(
        "string_unicode", what + " be valid Unicode: a lone surrogate (U+{code}) at character {at}", context
    )


def _unicode(value: object) -> object:
    """A string ``value`` that is not valid Unicode is a 422 (before pydantic's own checks, so that
    every field says the same); anything else goes on to them."""
    if isinstance(value, str) and (at := _lone_surrogate(value)) is not None:
        raise _not_unicode(value, at)
    return value


def no_nul(value: str) -> str:
    """``value``, or a 422 ``string_nul`` when it holds NUL (PostgreSQL text cannot)."""
    if "\x00" in value:
        raise PydanticCustomError("string_nul", "String should not contain NUL (U+0000)")
    return value


#: A string of a request: valid Unicode (a lone surrogate is a 422 naming the field).
Text = Annotated[str, BeforeValidator(_unicode)]


#: A name compared in the database (a client's): valid Unicode without NUL, which PostgreSQL text refuses.
Name = Annotated[str, BeforeValidator(_unicode), AfterValidator(no_nul)]


def unicode_json(value: object, where: str) -> object:
    """``value`` (parsed JSON) unchanged, or a 422 ``string_unicode`` naming the first string or key in
    it that holds a lone surrogate (``where`` names the field). Iterative: any depth json.loads gives."""
    try:  # the common case at C speed: it all encodes
        json.dumps(value, ensure_ascii=False).encode("utf-8")
        return value
    except (UnicodeEncodeError, RecursionError, TypeError, ValueError):
        pass  # find where (or let the field's own checks refuse what json cannot write)
    stack: list[tuple[str, object]] = [(where, value)]
    while stack:
        path, item = stack.pop()
        if isinstance(item, str) and (at := _lone_surrogate(item)) is not None:
            raise _not_unicode(item, at, path)
        if isinstance(item, dict):
            for key, inner in item.items():
                if isinstance(key, str) and (at := _lone_surrogate(key)) is not None:
                    raise _not_unicode(key, at, f"{path} (a key)")
                stack.append((f"{path}.{key}", inner))
        elif isinstance(item, list):
            stack.extend((f"{path}[{i}]", inner) for i, inner in enumerate(item))
    return value


def _rfc3339_only(value: object) -> object:
    """A time in a filter is an RFC 3339 string, never a number (the schema says so)."""
    if not isinstance(value, str):
        raise ValueError("must be an RFC 3339 date-time string")
    return value


#: A time a filter compares with: RFC 3339 (without an offset: UTC).
FilterTime = Annotated[datetime, BeforeValidator(_rfc3339_only)]


class Message(BaseModel):
    """An error answer: ``detail`` says what is wrong in one line."""

    detail: str


class Readiness(BaseModel):
    """GET /readyz: whether the service can plan now, and why not."""

    status: Literal["ok", "unavailable", "starting"]
    database: Literal["ok", "unavailable"]
    workers: int = Field(description="Workers with a heartbeat younger than WORKER_STALE_S.")
    auth: Literal["keys", "open"] = Field(description="open: no client key is configured, every client sees all.")
    overdue_jobs: int = Field(
        default=0,
        description="Jobs a live worker holds past OVERRUN_FACTOR x their budget + OVERRUN_SLACK_S (503 once "
        "every live worker holds one).",
    )
    overrunning: int = Field(
        default=0,
        description="Planner threads that overran their budget, whose jobs were failed, still running (their "
        "workers moved on; a planner stuck in native code cannot be stopped from its thread).",
    )
