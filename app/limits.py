"""Request limits, as one ASGI middleware in front of the app.

* At most ``max_inflight`` requests at once; one more is answered 503 with ``Retry-After``.
* A body over ``max_body_bytes`` is answered 413 before anything parses it: at once when its
  ``Content-Length`` says so, else as soon as the bytes read pass the cap (chunked uploads). A body
  within the cap is read here and handed on unchanged.
"""

from __future__ import annotations

import json

__all__ = ["RequestLimits"]


class RequestLimits:
    """ASGI middleware: in-flight cap (503) and body-size cap (413)."""

    def __init__(self, app, *, max_body_bytes: int, max_inflight: int, retry_after_s: int) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.max_inflight = max_inflight
        self.retry_after_s = retry_after_s
        self.inflight = 0

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if self.inflight >= self.max_inflight:
            await _answer(send, 503, "Too many requests at once; retry later", self.retry_after_s)
            return
        self.inflight += 1
        try:
            await self._limited(scope, receive, send)
        finally:
            self.inflight -= 1

    async def _limited(self, scope, receive, send) -> None:
        too_large = f"Request body over {self.max_body_bytes} bytes"
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and not length.isdigit():
            await _answer(send, 400, "Bad Content-Length")
            return
        if length is not None and int(length) > self.max_body_bytes:
            await _answer(send, 413, too_large)
            return
        if scope.get("method") not in ("POST", "PUT", "PATCH"):
            await self.app(scope, receive, send)
            return
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body_bytes:
                await _answer(send, 413, too_large)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        delivered = False

        async def replay():
            nonlocal delivered
            if not delivered:
                delivered = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


async def _answer(send, status: int, detail: str, retry_after_s: int | None = None) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if retry_after_s is not None:
        headers.append((b"retry-after", str(retry_after_s).encode()))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
