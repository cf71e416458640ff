"""GET /docs (Swagger UI) and GET /redoc (ReDoc) from assets served under /static, so the API's own
docs work on a network without the internet.

The assets are vendored from their npm packages with their licences beside them: swagger-ui-dist
5.36.0 in ``app/static/swagger-ui`` (Apache-2.0) and redoc 2.5.4 in ``app/static/redoc`` (MIT);
docs/service.md says how to refresh them. Neither page asks another host for anything (no CDN,
no web fonts).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse

router = APIRouter(include_in_schema=False)

__all__ = ["OAUTH2_REDIRECT", "router"]

OAUTH2_REDIRECT = "/docs/oauth2-redirect"


def _prefix(request: Request) -> str:
    return request.scope.get("root_path", "").rstrip("/")


@router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    """Swagger UI on the service's OpenAPI schema."""
    root = _prefix(request)
    return get_swagger_ui_html(
        openapi_url=root + (request.app.openapi_url or "/openapi.json"),
        title=f"{request.app.title} - Swagger UI",
        swagger_js_url=f"{root}/static/swagger-ui/swagger-ui-bundle.js",
        swagger_css_url=f"{root}/static/swagger-ui/swagger-ui.css",
        swagger_favicon_url=f"{root}/static/swagger-ui/favicon-32x32.png",
        oauth2_redirect_url=root + OAUTH2_REDIRECT,
    )


@router.get(OAUTH2_REDIRECT)
def swagger_ui_redirect() -> HTMLResponse:
    """Swagger UI's OAuth2 redirect page."""
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    """ReDoc on the service's OpenAPI schema (system fonts: no web fonts fetched)."""
    root = _prefix(request)
    return get_redoc_html(
        openapi_url=root + (request.app.openapi_url or "/openapi.json"),
        title=f"{request.app.title} - ReDoc",
        redoc_js_url=f"{root}/static/redoc/redoc.standalone.js",
        redoc_favicon_url=f"{root}/static/swagger-ui/favicon-32x32.png",
        with_google_fonts=False,
    )
