"""Signed, expiring share tokens for a mission's map link (``/missions/{id}/map?token=...``).

A token is ``"<expires_at>.<hex>"``: the expiry in Unix seconds and HMAC-SHA256(secret,
``"<mission_id>.<expires_at>"``) in hex. It opens one mission's map until it expires; nothing is
stored server-side, and changing the secret revokes every token.
"""

from __future__ import annotations

import hashlib
import hmac

__all__ = ["check_share_token", "make_share_token"]


def _mac(mission_id: str, expires_at: int, secret: str) -> str:
    if not secret:
        raise ValueError("the share-token secret must not be empty.")
    return hmac.new(secret.encode(), f"{mission_id}.{expires_at}".encode(), hashlib.sha256).hexdigest()


def make_share_token(mission_id: str, secret: str, *, expires_at: int) -> str:
    """A token opening ``mission_id``'s map until ``expires_at`` (Unix seconds, UTC)."""
    if expires_at < 0:
        raise ValueError("expires_at must be a Unix time in seconds (>= 0).")
    return f"{int(expires_at)}.{_mac(mission_id, int(expires_at), secret)}"


def check_share_token(token: str, mission_id: str, secret: str, *, now: float) -> bool:
    """Whether ``token`` opens ``mission_id``'s map at ``now`` (Unix seconds): signed with
    ``secret`` for this mission and not expired. The signatures are compared in constant time."""
    stamp, _, mac = token.partition(".")
    if not stamp.isdigit() or not mac:
        return False
    expires_at = int(stamp)
    valid = hmac.compare_digest(_mac(mission_id, expires_at, secret), mac)
    return valid and now < expires_at
