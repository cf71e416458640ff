"""Durable webhooks: the workers deliver each finished mission's summary, signed, to its ``callback_url``.

A mission with a ``callback_url`` gets a row in ``webhook_deliveries`` when it is stored; it falls
due when the mission is done or failed (in the same transaction). Every worker runs a
:class:`WebhookSender` thread beside its loop: it claims the try due longest (a lease and a fencing
token, :func:`app.crud.claim_delivery`, which counts the try), POSTs the mission's JSON
(:func:`app.webhooks.post_once`) and records the outcome (:func:`app.crud.record_delivery`):
delivered, due again after ``WEBHOOK_BACKOFF_S * 2**(n - 1)`` seconds, or failed once
``WEBHOOK_ATTEMPTS`` tries are made or a 4xx says retrying cannot help. Nothing is held in memory
between tries, so a restart (or another worker) resumes a delivery where it stood; a try cut off
by a dead worker is made again once its lease runs out: delivery is **at least once**, and the
receiver should treat the mission id (with its status) as the idempotency key.
"""

from __future__ import annotations

import logging
import threading
import time

import httpx
from sqlalchemy.orm import Session, sessionmaker

from . import crud
from .config import Settings
from .schemas import MissionPublic
from .webhooks import encode, post_once, retry_delay, validate_callback_url

__all__ = ["TIMEOUT_S", "WebhookSender", "deliver_due"]

log = logging.getLogger("uavplan.callbacks")

#: Seconds one try may take (the request's timeout); its claim's lease is this plus a margin.
TIMEOUT_S = 10.0
_LEASE_MARGIN_S = 5.0
#: Backoff growth between tries.
FACTOR = 2.0


def deliver_due(settings: Settings, sessions: sessionmaker[Session], http: httpx.Client) -> bool:
    """Make the webhook try due longest, if any, and record it; False when none was due.

    The URL is checked again against this worker's allow-list (it may have changed since the
    mission was accepted): off the list, the delivery fails with no request sent.
    """
    with sessions() as session:
        claim = crud.claim_delivery(session, TIMEOUT_S + _LEASE_MARGIN_S)
    if claim is None:
        return False
    try:
        validate_callback_url(claim.url, settings.webhook_hosts())
    except ValueError as exc:
        with sessions() as session:
            crud.record_delivery(session, claim, status=None, error=str(exc), retry_at=None, tried=False)
        return True
    with sessions() as session:
        found = crud.get_mission(session, claim.mission_id)
    if found is None:  # deleted meanwhile (cascade removes the row too)
        return True
    body = encode(MissionPublic.of(*found).model_dump(mode="json"))
    status, error = post_once(claim.url, body, secret=settings.webhook_secret, http=http)
    wait = None if error is None else retry_delay(
        status, claim.attempt, settings.webhook_attempts, settings.webhook_backoff_s, FACTOR
    )  # fmt: skip
    with sessions() as session:
        crud.record_delivery(
            session, claim, status=status, error=error, retry_at=None if wait is None else time.time() + wait
        )
    return True


class WebhookSender:
    """A worker's webhook thread: while ``stop`` is unset, make every due try, then look again after
    ``POLL_S``. Started only where webhooks are on (WEBHOOK_ALLOWED_HOSTS and WEBHOOK_SECRET set)."""

    def __init__(self, settings: Settings, sessions: sessionmaker[Session]) -> None:
        self.settings = settings
        self.sessions = sessions

    def run(self, stop: threading.Event) -> None:
        with httpx.Client(timeout=TIMEOUT_S, follow_redirects=False) as http:
            while not stop.is_set():
                try:
                    busy = deliver_due(self.settings, self.sessions, http)
                except Exception:  # the database away, a bug: log it and look again later
                    log.warning("webhook delivery failed; retrying", exc_info=True)
                    busy = False
                if not busy:
                    stop.wait(self.settings.poll_s)

    def start(self, stop: threading.Event) -> threading.Thread | None:
        """The sender's daemon thread, started; None where webhooks are off on this worker."""
        if not (self.settings.webhook_hosts() and self.settings.webhook_secret):
            return None
        thread = threading.Thread(target=self.run, args=(stop,), name="uavplan-webhooks", daemon=True)
        thread.start()
        return thread
