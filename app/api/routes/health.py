"""GET /healthz: 200 once migrations ran and the embedded worker (if any) is warm, else 503."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response, status

router = APIRouter(tags=["health"])


@router.get("/healthz", responses={503: {"description": "Starting up"}})
def healthz(request: Request, response: Response) -> dict[str, str]:
    ready = request.app.state.ready.is_set()
    if not ready:
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
    return {"status": "ok" if ready else "starting"}
