"""Webhook deliveries (the workers): due when the mission ends, claimed with a lease, recorded."""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session

from app.api.schemas import rfc3339
from app.db.crud.common import claim_first, rowcount
from app.db.orm import Mission, WebhookDelivery

__all__ = ["CallbackState", "DeliveryClaim", "claim_delivery", "record_delivery"]


@dataclass(frozen=True)
class CallbackState:
    """A mission's webhook as the API shows it (``missions.callback``, a copy of its delivery row):
    ``pending``, ``delivered`` or ``failed`` after ``attempts`` tries, the last HTTP status, when it was
    delivered and when it is tried next (RFC 3339, UTC) and the last failure in words.

    ``tried`` False: the state of a mission just stored, before any try was recorded, kept as its
    ``state`` and ``attempts`` only.
    """

    state: str
    attempts: int
    last_status: int | None = None
    delivered_at: str | None = None
    last_error: str | None = None
    next_try_at: str | None = None
    tried: bool = True

    @classmethod
    def queued(cls) -> CallbackState:
        """The webhook of a mission just stored: pending, not tried yet."""
        return cls("pending", 0, tried=False)

    @classmethod
    def from_json(cls, stored: Mapping[str, Any]) -> CallbackState:
        """The state of a ``missions.callback`` column."""
        if "last_status" not in stored:
            return cls(stored["state"], stored["attempts"], tried=False)
        keys = ("last_status", "delivered_at", "last_error", "next_try_at")
        return cls(stored["state"], stored["attempts"], *(stored[key] for key in keys))

    def to_json(self) -> dict[str, Any]:
        """The JSON the ``missions.callback`` column keeps."""
        record: dict[str, Any] = {"state": self.state, "attempts": self.attempts}
        if not self.tried:
            return record
        return record | {
            "last_status": self.last_status,
            "delivered_at": self.delivered_at,
            "last_error": self.last_error,
            "next_try_at": self.next_try_at,
        }


# -- webhook deliveries (the workers) -----------------------------------------------------
@dataclass(frozen=True)
class DeliveryClaim:
    """One webhook try claimed by a worker: the delivery, its mission and URL, the claim's fencing
    token and the try's number (1 for the first)."""

    delivery_id: int
    mission_id: str
    url: str
    token: str
    attempt: int


def webhook_due(session: Session, mission_id: str, now: float) -> None:
    """Mission ``mission_id``'s webhook (if any) due at ``now``: it has finished (in the open transaction)."""
    session.execute(
        update(WebhookDelivery)
        .where(
            WebhookDelivery.mission_id == mission_id,
            WebhookDelivery.state == "pending",
            WebhookDelivery.next_at.is_(None),
        )
        .values(next_at=now)
    )


def _due(now: float):
    """Pending, its next try due, and no try under way (or the one under way lost its lease)."""
    return and_(
        WebhookDelivery.state == "pending",
        WebhookDelivery.next_at <= now,
        or_(WebhookDelivery.lease_until.is_(None), WebhookDelivery.lease_until < now),
    )


def claim_delivery(session: Session, lease_s: float, now: float | None = None) -> DeliveryClaim | None:
    """Claim the webhook try due longest for ``lease_s`` seconds, counting it (``attempts`` + 1), or None.

    As :func:`claim_job` (both by :func:`~app.db.crud.common.claim_first`): ``SELECT ... FOR UPDATE
    SKIP LOCKED`` then an ``UPDATE ... WHERE`` on the same state; a try whose worker died is due again
    once its lease has run out, so a receiver may get a delivery more than once (at least once).
    ``now`` (epoch seconds) is for tests.
    """
    now = time.time() if now is None else now
    due = (
        select(WebhookDelivery.id, WebhookDelivery.mission_id, WebhookDelivery.url, WebhookDelivery.attempts)
        .where(_due(now))
        .order_by(WebhookDelivery.next_at, WebhookDelivery.id)
    )
    values = {"lease_until": now + lease_s, "attempts": WebhookDelivery.attempts + 1}
    claimed = claim_first(
        session,
        due,
        WebhookDelivery,
        _due(now),
        values,
        then=lambda delivery_id: _mirror_delivery(session, delivery_id),
    )
    if claimed is None:
        return None
    row, token = claimed
    return DeliveryClaim(row.id, row.mission_id, row.url, token, row.attempts + 1)


def record_delivery(
    session: Session,
    claim: DeliveryClaim,
    *,
    status: int | None,
    error: str | None,
    retry_at: float | None,
    tried: bool = True,
    now: float | None = None,
) -> bool:
    """Record the outcome of ``claim``'s try: delivered (a 2xx ``status``), else pending again until
    ``retry_at`` (epoch seconds), or failed for good when ``retry_at`` is None. ``tried`` False: no
    request was sent (the try is not counted). False when the try is no longer ``claim``'s."""
    now = time.time() if now is None else now
    delivered = status is not None and 200 <= status < 300
    values: dict = {"claim_token": None, "lease_until": None, "last_status": status, "last_error": error}
    if delivered:
        values.update(state="delivered", delivered_at=now, next_at=None, last_error=None)
    elif retry_at is None:
        values.update(state="failed", next_at=None)
    else:
        values.update(state="pending", next_at=retry_at)
    if not tried:
        values["attempts"] = WebhookDelivery.attempts - 1
    result = session.execute(
        update(WebhookDelivery)
        .where(WebhookDelivery.id == claim.delivery_id, WebhookDelivery.claim_token == claim.token)
        .values(**values)
    )
    if rowcount(result) != 1:
        session.rollback()
        return False
    _mirror_delivery(session, claim.delivery_id)
    session.commit()
    return True


def _mirror_delivery(session: Session, delivery_id: int) -> None:
    """Copy the delivery's state to its mission's ``callback`` (what the API shows; in the open transaction)."""
    from datetime import UTC, datetime

    def stamp(epoch: float | None) -> str | None:
        return rfc3339(datetime.fromtimestamp(epoch, UTC)) if epoch is not None else None

    row = session.execute(select(WebhookDelivery).where(WebhookDelivery.id == delivery_id)).scalar_one()
    session.refresh(row)
    state = CallbackState(
        row.state,
        row.attempts,
        row.last_status,
        stamp(row.delivered_at),
        row.last_error,
        stamp(row.next_at) if row.state == "pending" else None,
    )
    session.execute(update(Mission).where(Mission.id == row.mission_id).values(callback=state.to_json()))
