"""GET /docs (Swagger UI) and GET /redoc (ReDoc) from assets served under /static, so the API's own
docs work on a network without the internet.

The assets are vendored from their npm packages with their licences beside them: swagger-ui-dist
5.36.0 in ``app/api/static/vendor/swagger-ui`` (Apache-2.0) and redoc 2.5.4 in ``app/api/static/vendor/redoc`` (MIT);
docs/service.md says how to refresh them. Neither page asks another host for anything (no CDN,
no web fonts, no Swagger validator badge); both are served with a Content-Security-Policy that
keeps the browser on this host (ReDoc's bundle links a logo at its vendor's CDN: the policy blocks
it, and ReDoc hides an image that does not load).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse

router = APIRouter(include_in_schema=False)

__all__ = ["CSP", "OAUTH2_REDIRECT", "router"]

OAUTH2_REDIRECT = "/docs/oauth2-redirect"
#: Everything from this host; inline scripts and styles (both pages' own), images as data: URIs and
#: ReDoc's search worker from a blob: URL.
CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; worker-src 'self' blob:; connect-src 'self'; frame-ancestors 'self'"
)


#: Both pages' favicon (Swagger UI's), under the root path.
_FAVICON = "/static/swagger-ui/favicon-32x32.png"


def _offline(page: HTMLResponse) -> HTMLResponse:
    page.headers["Content-Security-Policy"] = CSP
    return page


def _prefix(request: Request) -> str:
    return request.scope.get("root_path", "").rstrip("/")


def _schema_url(request: Request) -> str:
    """The service's OpenAPI schema, under the root path, which both pages show."""
    return _prefix(request) + (request.app.openapi_url or "/openapi.json")


def _title(request: Request, viewer: str) -> str:
    """A page's title: the service's, then the viewer's name."""
    return f"{request.app.title} - {viewer}"


@router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    """Swagger UI on the service's OpenAPI schema."""
    root = _prefix(request)
    page = get_swagger_ui_html(
        openapi_url=_schema_url(request),
        title=_title(request, "Swagger UI"),
        swagger_js_url=f"{root}/static/swagger-ui/swagger-ui-bundle.js",
        swagger_css_url=f"{root}/static/swagger-ui/swagger-ui.css",
        swagger_favicon_url=root + _FAVICON,
        oauth2_redirect_url=root + OAUTH2_REDIRECT,
        swagger_ui_parameters={"validatorUrl": None},  # no badge fetched from validator.swagger.io
    )
    return _offline(page)


@router.get(OAUTH2_REDIRECT)
def swagger_ui_redirect() -> HTMLResponse:
    """Swagger UI's OAuth2 redirect page."""
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    """ReDoc on the service's OpenAPI schema (system fonts: no web fonts fetched)."""
    root = _prefix(request)
    page = get_redoc_html(
        openapi_url=_schema_url(request),
        title=_title(request, "ReDoc"),
        redoc_js_url=f"{root}/static/redoc/redoc.standalone.js",
        redoc_favicon_url=root + _FAVICON,
        with_google_fonts=False,
    )
    return _offline(page)
