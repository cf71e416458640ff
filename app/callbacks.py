"""A finished mission's webhook: its summary POSTed, signed, to its ``callback_url`` in the background.

The worker calls :func:`deliver_in_background` once a mission is done or failed; a daemon thread
makes the delivery (:func:`app.webhooks.deliver`: WEBHOOK_ATTEMPTS tries with exponential backoff
from WEBHOOK_BACKOFF_S) and records its outcome on the mission (``missions.callback``), so the
worker loop goes on at once. A delivery cut off by the process ending is left ``pending``.
"""

from __future__ import annotations

import logging
import threading

from sqlalchemy.orm import Session, sessionmaker

from . import crud
from .config import Settings
from .schemas import MissionPublic, rfc3339
from .webhooks import deliver, validate_callback_url

__all__ = ["deliver_in_background"]

log = logging.getLogger("uavplan.callbacks")


def deliver_in_background(
    settings: Settings, sessions: sessionmaker[Session], mission_id: str
) -> threading.Thread | None:
    """Start delivering mission ``mission_id``'s webhook; the thread, or None without a callback_url."""
    with sessions() as session:
        found = crud.get_mission(session, mission_id)
        if found is None or not (found[0].request or {}).get("callback_url"):
            return None
        url = found[0].request["callback_url"]
        payload = MissionPublic.of(*found).model_dump(mode="json")
    thread = threading.Thread(
        target=_deliver, args=(settings, sessions, mission_id, url, payload), name=f"webhook-{mission_id[:8]}"
    )
    thread.daemon = True
    thread.start()
    return thread


def _deliver(settings: Settings, sessions: sessionmaker[Session], mission_id: str, url: str, payload: dict) -> None:
    """One delivery, then its record on the mission; the URL is checked again against this worker's
    allow-list (it may have changed since the mission was accepted)."""
    try:
        if not (settings.webhook_hosts() and settings.webhook_secret):
            raise ValueError("webhooks are off on this worker (WEBHOOK_ALLOWED_HOSTS / WEBHOOK_SECRET)")
        validate_callback_url(url, settings.webhook_hosts())
    except ValueError as exc:
        state = {"state": "failed", "attempts": 0, "last_status": None, "delivered_at": None, "last_error": str(exc)}
    else:
        delivery = deliver(
            url,
            payload,
            secret=settings.webhook_secret,
            attempts=settings.webhook_attempts,
            backoff_s=settings.webhook_backoff_s,
        )
        state = {"state": "delivered" if delivery.delivered else "failed", **delivery.as_dict()}
        state["delivered_at"] = rfc3339(delivery.delivered_at) if delivery.delivered_at else None
    try:
        with sessions() as session:
            crud.set_callback(session, mission_id, state)
    except Exception:
        log.warning("could not record the webhook delivery of mission %s", mission_id, exc_info=True)
