"""Mission webhooks: callback URL checks, HMAC-SHA256 signatures, delivery with retries.

A mission may name a ``callback_url``; when it finishes, the worker POSTs the mission's JSON there:

* :func:`validate_callback_url`: http(s) only, no credentials in the URL, host on the configured
  allow-list (an entry ``example.org`` allows that host, ``*.example.org`` its subdomains);
* :func:`signature`: ``sha256=<hex>`` of HMAC-SHA256(secret, ``"<timestamp>." + body``), sent as
  :data:`SIGNATURE_HEADER` beside :data:`TIMESTAMP_HEADER` (Unix seconds), so a receiver can reject
  replays; :func:`verify` is the receiver's check (constant time);
* :func:`post_once`: one signed POST, its status (None: no answer) and the failure in words;
  :func:`retry_delay`: whether a failed try is worth another (a connection error, 408, 429 or 5xx;
  any other 4xx is final) and after how long, ``backoff_s * factor**(n - 1)`` seconds after the
  n-th failure. The workers drive durable deliveries with these (:mod:`app.callbacks`);
* :func:`deliver`: the same rule in one call, up to ``attempts`` POSTs with the waits in between,
  returning a :class:`Delivery` record.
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
    "encode",
    "post_once",
    "retry_delay",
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


def post_once(url: str, body: bytes, *, secret: str, http: httpx.Client, clock: Callable[[], float] = time.time):
    """One POST of the JSON ``body``, signed at ``clock()``: ``(status, error)``, status None when no
    answer came (error says why), error None on a 2xx. Redirects are not followed."""
    stamp = int(clock())
    headers = {
        "content-type": "application/json",
        TIMESTAMP_HEADER: str(stamp),
        SIGNATURE_HEADER: signature(body, secret, stamp),
    }
    try:
        status = http.post(url, content=body, headers=headers).status_code
    except httpx.HTTPError as exc:
        return None, f"{type(exc).__name__}: {exc}"[:500]
    return status, None if 200 <= status < 300 else f"HTTP {status}"


def retry_delay(status: int | None, attempt: int, attempts: int, backoff_s: float, factor: float) -> float | None:
    """Seconds to wait before the next try after failed try number ``attempt`` (1-based) of
    ``attempts``, answered ``status`` (None: no answer); None when there is to be no other try
    (the tries are used up, or a 4xx other than 408 / 429 says retrying cannot help)."""
    if status is not None and status < 500 and status not in _RETRY_STATUSES:
        return None
    if attempt >= attempts:
        return None
    return backoff_s * factor ** (attempt - 1)


def encode(payload: dict) -> bytes:
    """The webhook body: compact JSON with sorted keys (what the signature covers)."""
    return json.dumps(payload, separators=(",", ":"), sort_keys=True).encode()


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
    """POST ``payload`` as signed JSON to ``url``, retrying with exponential backoff, in this thread.

    ``url`` should have passed :func:`validate_callback_url`. Each attempt is signed afresh
    (its own timestamp). Redirects are not followed. ``sleep`` and ``clock`` are for tests.
    """
    if attempts < 1:
        raise ValueError("attempts must be at least 1.")
    if not (backoff_s >= 0 and factor >= 1 and timeout_s > 0):
        raise ValueError("backoff_s must be >= 0, factor >= 1 and timeout_s > 0.")
    body = encode(payload)
    own = client is None
    http = client or httpx.Client(timeout=timeout_s, follow_redirects=False)
    status, error = None, None
    try:
        for n in range(1, attempts + 1):
            # 1. One try: a 2xx delivers; a connection error, 408, 429 or 5xx may recover.
            status, error = post_once(url, body, secret=secret, http=http, clock=clock)
            if error is None:
                return Delivery(n, status, datetime.fromtimestamp(clock(), UTC))
            # 2. Back off before the next try (backoff_s, backoff_s * factor, ...), or give up.
            wait = retry_delay(status, n, attempts, backoff_s, factor)
            if wait is None:
                return Delivery(n, status, None, error)
            sleep(wait)
    finally:
        if own:
            http.close()
    return Delivery(attempts, status, None, error)
