"""Mission webhooks: callback URL checks, HMAC-SHA256 signatures, delivery with retries.

A mission may name a ``callback_url``; when it finishes, the worker POSTs the mission's JSON there:

* :func:`validate_callback_url`: http(s) only, no credentials in the URL, host on the configured
  allow-list (an entry ``example.org`` allows that host, ``*.example.org`` its subdomains);
* :func:`signature`: ``sha256=<hex>`` of HMAC-SHA256(secret, ``"<timestamp>." + body``), sent as
  :data:`SIGNATURE_HEADER` beside :data:`TIMESTAMP_HEADER` (Unix seconds), so a receiver can reject
  replays; :func:`verify` is the receiver's check (constant time);
* :func:`deliver`: up to ``attempts`` POSTs, waiting ``backoff_s * factor**(n - 1)`` seconds after
  the n-th failure (a connection error, 408, 429 or 5xx); any other 4xx ends the delivery at once.
  It returns a :class:`Delivery` record to store on the mission.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import time
from collections.abc import Callable, Collection
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from urllib.parse import urlsplit

import httpx

__all__ = [
    "SIGNATURE_HEADER",
    "TIMESTAMP_HEADER",
    "Delivery",
    "deliver",
    "signature",
    "validate_callback_url",
    "verify",
]

SIGNATURE_HEADER = "X-Uavplan-Signature"
TIMESTAMP_HEADER = "X-Uavplan-Timestamp"
#: Statuses worth another try: the receiver may recover.
_RETRY_STATUSES = frozenset({408, 429})


def validate_callback_url(url: str, allowed_hosts: Collection[str]) -> str:
    """``url`` unchanged if it may receive webhooks; raises ValueError saying why not.

    Parameters
    ----------
    url
        The mission's ``callback_url``.
    allowed_hosts
        Host names (``hooks.example.org``) or wildcards (``*.example.org``: any subdomain, not the
        domain itself); compared case-insensitively. Empty: no callback is allowed.
    """
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https"):
        raise ValueError(f"callback_url must be an http or https URL, not {parts.scheme or 'schemeless'!r}.")
    if parts.username is not None or parts.password is not None:
        raise ValueError("callback_url must not carry credentials (user:password@).")
    host = (parts.hostname or "").rstrip(".").lower()
    if not host:
        raise ValueError("callback_url must name a host.")
    try:
        parts.port  # noqa: B018 -- raises on a malformed port
    except ValueError:
        raise ValueError("callback_url has an invalid port.") from None
    for entry in (h.strip().rstrip(".").lower() for h in allowed_hosts):
        if host == entry or (entry.startswith("*.") and host.endswith(entry[1:])):
            return url
    raise ValueError(f"callback_url host {host!r} is not on the allow-list of webhook hosts.")


def signature(body: bytes, secret: str, timestamp: int) -> str:
    """``sha256=<hex>``: HMAC-SHA256 with ``secret`` over ``b"<timestamp>." + body``."""
    if not secret:
        raise ValueError("the webhook secret must not be empty.")
    mac = hmac.new(secret.encode(), f"{int(timestamp)}.".encode() + body, hashlib.sha256)
    return "sha256=" + mac.hexdigest()


def verify(body: bytes, secret: str, timestamp: str, signed: str, *, now: float, tolerance_s: float = 300.0) -> bool:
    """Whether ``signed`` is the signature of ``body`` at ``timestamp`` (header values), no older
    than ``tolerance_s`` seconds at ``now`` (Unix seconds); constant-time comparison."""
    try:
        stamp = int(timestamp)
    except ValueError:
        return False
    if abs(now - stamp) > tolerance_s:
        return False
    return hmac.compare_digest(signature(body, secret, stamp), signed)


@dataclass(frozen=True)
class Delivery:
    """What happened to one webhook: tries made, the last HTTP status (None: no answer), when it
    was delivered (UTC; None: not delivered) and the last failure in words."""

    attempts: int
    last_status: int | None
    delivered_at: datetime | None
    last_error: str | None = None

    @property
    def delivered(self) -> bool:
        """Whether a 2xx answer came back."""
        return self.delivered_at is not None

    def as_dict(self) -> dict:
        """JSON-ready: ``delivered_at`` as an RFC 3339 string."""
        record = asdict(self)
        record["delivered_at"] = self.delivered_at.isoformat() if self.delivered_at else None
        return record


def deliver(
    url: str,
    payload: dict,
    *,
    secret: str,
    attempts: int = 5,
    backoff_s: float = 1.0,
    factor: float = 2.0,
    timeout_s: float = 10.0,
    client: httpx.Client | None = None,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.time,
) -> Delivery:
    """POST ``payload`` as signed JSON to ``url``, retrying with exponential backoff.

    ``url`` should have passed :func:`validate_callback_url`. Each attempt is signed afresh
    (its own timestamp). Redirects are not followed. ``sleep`` and ``clock`` are for tests.
    """
    if attempts < 1:
        raise ValueError("attempts must be at least 1.")
    if not (backoff_s >= 0 and factor >= 1 and timeout_s > 0):
        raise ValueError("backoff_s must be >= 0, factor >= 1 and timeout_s > 0.")
    body = json.dumps(payload, separators=(",", ":"), sort_keys=True).encode()
    own = client is None
    http = client or httpx.Client(timeout=timeout_s, follow_redirects=False)
    status, error = None, None
    try:
        for n in range(1, attempts + 1):
            stamp = int(clock())
            headers = {
                "content-type": "application/json",
                TIMESTAMP_HEADER: str(stamp),
                SIGNATURE_HEADER: signature(body, secret, stamp),
            }
            # 1. One try: a 2xx delivers; a connection error, 408, 429 or 5xx may recover.
            try:
                status, error = http.post(url, content=body, headers=headers).status_code, None
            except httpx.HTTPError as exc:
                status, error = None, f"{type(exc).__name__}: {exc}"
            if status is not None and 200 <= status < 300:
                return Delivery(n, status, datetime.fromtimestamp(clock(), UTC))
            if status is not None:
                error = f"HTTP {status}"
                if status < 500 and status not in _RETRY_STATUSES:
                    return Delivery(n, status, None, error)
            # 2. Back off before the next try: backoff_s, backoff_s * factor, ...
            if n < attempts:
                sleep(backoff_s * factor ** (n - 1))
    finally:
        if own:
            http.close()
    return Delivery(attempts, status, None, error)
