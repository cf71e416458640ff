"""The FastAPI application: ``create_app(settings)``; served by ``uavplan serve`` (uvicorn).

Start-up applies the Alembic migrations, registers the shipped weights, and (by default) starts
the embedded, supervised worker. ``GET /livez`` answers while the process does; ``GET /readyz``
(alias ``/healthz``) answers 200 only while the database answers and a worker has a fresh
heartbeat. A database that is away, a connection pool that stays full or a full planning queue
is a 503 with ``Retry-After``, never a 500. Importing this module imports neither torch nor any
planner.
"""

from __future__ import annotations

import json
import logging
import math
import re
import reprlib
import secrets
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from anyio.to_thread import current_default_thread_limiter
from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import InterfaceError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.api.middleware import RequestLimits
from app.api.routes import admin, docs, exports, health, maps, missions, models
from app.api.waiter import MissionWaiter
from app.core.config import Settings, get_settings
from app.core.db import engine_for, make_session_factory, upgrade
from app.core.security import key_sha256
from app.db import crud
from app.service import registry

__all__ = ["create_app"]

log = logging.getLogger("uavplan.api")

#: The longest input an error message quotes (characters of its JSON form).
ECHO_CHARS = 100


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app for ``settings`` (default: from the environment)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        cfg = app.state.settings
        current_default_thread_limiter().total_tokens = cfg.request_threads
        engine = engine_for(cfg)
        upgrade(engine)
        app.state.sessions = make_session_factory(engine)
        with app.state.sessions() as session:
            for kind in registry.SHIPPED_FILES:
                registry.register_shipped_weights(session, cfg.weights_dir, kind)
            if not (app.state.settings_keys or crud.has_api_keys(session)):
                log.warning("no client keys configured (API_KEYS): the service runs open, every client sees all")
        app.state.waiter = MissionWaiter(app.state.sessions, min(cfg.poll_s, 0.1))
        await app.state.waiter.start()
        stop = None
        if cfg.embedded_worker:
            from app.service.worker import start_embedded

            thread, stop, ready = start_embedded(cfg, app.state.sessions, on_finish=app.state.waiter.notify)
            threading.Thread(target=lambda: ready.wait() and app.state.ready.set(), daemon=True).start()
        else:
            app.state.ready.set()
        yield
        await app.state.waiter.stop()
        if stop is not None:
            stop.set()
            thread.join(timeout=5)
        engine.dispose()

    app = FastAPI(
        title="uavplan",
        summary="Mission planning for heterogeneous UAV fleets (LSH-TOP): WGS84 in, GeoJSON routes out.",
        version="0.1.0",
        lifespan=lifespan,
        docs_url=None,  # served by app.api.routes.docs from the vendored assets in /static (app/api/static/vendor)
        redoc_url=None,
    )
    cfg = settings or get_settings()
    app.state.settings = cfg
    app.state.settings_keys = {key_sha256(key): name for name, key in cfg.client_keys().items()}
    app.state.ready = threading.Event()
    app.state.share_secret = cfg.share_secret or secrets.token_urlsafe(32)  # empty: links die with the process
    # Starlette types a handler as taking any Exception; each of ours takes the one class it is registered for.
    app.add_exception_handler(RequestValidationError, _validation_error)  # type: ignore[arg-type]
    app.add_exception_handler(OperationalError, _unavailable)
    app.add_exception_handler(InterfaceError, _unavailable)
    app.add_exception_handler(PoolTimeout, _unavailable)
    app.add_exception_handler(crud.Overloaded, _overloaded)
    app.add_exception_handler(StarletteHTTPException, _http_error)  # type: ignore[arg-type]
    for module in (health, missions, maps, exports, models, admin, docs):
        app.include_router(module.router)
    app.mount("/static", StaticFiles(directory=Path(__file__).parent / "api" / "static" / "vendor"), name="static")
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]  # FastAPI's documented way to extend the schema
    origins = [o.strip() for o in cfg.cors_origins.split(",") if o.strip()]
    if origins:
        from fastapi.middleware.cors import CORSMiddleware

        app.add_middleware(CORSMiddleware, allow_origins=origins, allow_methods=["*"], allow_headers=["*"])
    app.add_middleware(
        RequestLimits,
        max_body_bytes=cfg.max_body_bytes,
        max_inflight=cfg.max_inflight,
        max_inflight_per_client=cfg.client_max_inflight,
        retry_after_s=cfg.retry_after_s,
    )
    return app


def _openapi(app: FastAPI) -> dict:
    """The OpenAPI schema with this service's configured limits and served planners in it."""
    if app.openapi_schema is None:
        from models.planners import served_planners

        cfg = app.state.settings
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary, routes=app.routes)
        parts = schema["components"]["schemas"]
        mission = parts["MissionCreate"]["properties"]
        mission["targets"]["maxItems"] = cfg.max_targets
        mission["fleet"]["maxItems"] = cfg.max_uavs
        mission["time_budget_s"]["maximum"] = cfg.max_time_budget_s
        for option in mission["planner"]["anyOf"]:
            if option.get("type") == "string":
                option["enum"] = served_planners()
        parts["RetrainCreate"]["properties"]["steps"]["maximum"] = cfg.max_train_steps
        app.openapi_schema = schema
    return app.openapi_schema


async def _http_error(request: Request, exc: StarletteHTTPException):
    """Starlette's answers, with a 405's ``Allow`` listing every method of the path (not only the
    first route's), as the OpenAPI schema documents them."""
    if exc.status_code == status.HTTP_405_METHOD_NOT_ALLOWED:
        allowed = sorted(
            method.upper()
            for template, methods in _openapi(request.app)["paths"].items()
            if re.fullmatch(re.sub(r"\\{[^/]+?\\}", "[^/]+", re.escape(template)), request.url.path)
            for method in methods
        )
        if allowed:
            exc = StarletteHTTPException(exc.status_code, exc.detail, headers={"Allow": ", ".join(allowed)})
    if isinstance(exc.detail, str) and not exc.detail.isascii():  # it may quote a client's string
        exc = StarletteHTTPException(exc.status_code, _printable(exc.detail), headers=exc.headers)
    return await http_exception_handler(request, exc)


def _retry_after(request: Request) -> dict[str, str]:
    return {"Retry-After": str(request.app.state.settings.retry_after_s)}


async def _unavailable(request: Request, exc: Exception) -> JSONResponse:
    """The database is away or its pool stayed full: 503, retry later."""
    log.warning("%s %s: database unavailable (%s)", request.method, request.url.path, type(exc).__name__)
    return JSONResponse(
        {"detail": "Database unavailable; retry later"}, status.HTTP_503_SERVICE_UNAVAILABLE, _retry_after(request)
    )


async def _overloaded(request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(
        {"detail": "Planning queue full; retry later"}, status.HTTP_503_SERVICE_UNAVAILABLE, _retry_after(request)
    )


async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    """422 with FastAPI's usual ``detail`` list; inputs are quoted only as a short prefix, a
    non-finite input (NaN, inf) as a string, and a string that UTF-8 cannot encode (a lone surrogate,
    in an input or a key of ``loc``) with that character as a ``\\udxxx`` escape."""
    errors = [_short_input(error) for error in exc.errors()]
    return JSONResponse({"detail": _renderable(jsonable_encoder(errors))}, status.HTTP_422_UNPROCESSABLE_CONTENT)


def _short_input(error: dict) -> dict:
    if "input" not in error:
        return error
    try:
        text = json.dumps(jsonable_encoder(error["input"]))
    except (TypeError, ValueError, RecursionError):
        text = reprlib.repr(error["input"])
    if len(text) <= ECHO_CHARS:
        return error
    return {**error, "input": _printable(text[:ECHO_CHARS] + "...")}


def _printable(text: str) -> str:
    """``text`` as UTF-8 can encode it: a lone surrogate becomes its ``\\udxxx`` escape."""
    return text if text.isascii() else text.encode("utf-8", "backslashreplace").decode("utf-8")


def _renderable(value):
    """``value`` as JSON can carry it: a non-finite float as a string, strings :func:`_printable`."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, str):
        return _printable(value)
    if isinstance(value, dict):
        return {_renderable(k): _renderable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_renderable(v) for v in value]
    return value
