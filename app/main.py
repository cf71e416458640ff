"""The FastAPI application: ``create_app(settings)``; served by ``uavplan serve`` (uvicorn).

Start-up applies the Alembic migrations, registers the shipped weights, and (by default) starts
the embedded worker; ``GET /healthz`` answers 200 once that is done. Importing this module
imports neither torch nor any planner.
"""

from __future__ import annotations

import math
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from . import crud
from .api.routes import admin, health, missions, models
from .config import Settings, get_settings
from .db import make_engine, make_session_factory, upgrade

__all__ = ["create_app"]


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app for ``settings`` (default: from the environment)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        cfg = app.state.settings
        engine = make_engine(cfg.database_url)
        upgrade(engine)
        app.state.sessions = make_session_factory(engine)
        with app.state.sessions() as session:
            for kind in crud.SHIPPED_FILES:
                crud.register_shipped_weights(session, cfg.weights_dir, kind)
        stop = None
        if cfg.embedded_worker:
            from .worker import start_embedded

            thread, stop, ready = start_embedded(cfg, app.state.sessions)
            threading.Thread(target=lambda: ready.wait() and app.state.ready.set(), daemon=True).start()
        else:
            app.state.ready.set()
        yield
        if stop is not None:
            stop.set()
            thread.join(timeout=5)
        engine.dispose()

    app = FastAPI(
        title="uavplan",
        summary="Mission planning for heterogeneous UAV fleets (LSH-TOP): WGS84 in, GeoJSON routes out.",
        version="0.1.0",
        lifespan=lifespan,
    )
    app.state.settings = settings or get_settings()
    app.state.ready = threading.Event()
    app.add_exception_handler(RequestValidationError, _validation_error)
    for module in (health, missions, models, admin):
        app.include_router(module.router)
    return app


async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    """422 with FastAPI's usual ``detail`` list; a non-finite input (NaN, inf) is echoed as a string."""
    return JSONResponse({"detail": _finite(jsonable_encoder(exc.errors()))}, status.HTTP_422_UNPROCESSABLE_CONTENT)


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
