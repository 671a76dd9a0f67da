"""The FastAPI application: ``create_app(settings)`` builds one; ``app`` is the default instance
(``uvicorn app.main:app``). At start (lifespan) it applies the Alembic migrations, marks jobs a previous
process left unfinished as failed (embedded runner; queue jobs belong to the workers), and serves the
viewer at ``/`` from ``static/``."""

from __future__ import annotations

import importlib
import logging
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline

from app.api.routes.progress import ProgressIds
from app.core.config import VERSION, Settings, get_settings
from app.core.errors import install_error_handlers
from app.core.guards import TrustedHosts, UnexpectedErrors
from app.core.limits import BodySizeLimitMiddleware
from app.services.container import Services
from app.services.jobs import JobRunner

log = logging.getLogger("vmatch.api")
STATIC_DIR = Path(__file__).resolve().parents[1] / "static"

# Our routers, then the ones another module owns (included when present in this checkout).
_ROUTERS = (
    "health",
    "models",
    "fit",
    "match",
    "galleries",
    "images",
    "jobs",
    "recognize",
    "previews",
    "calibrations",
    "progress",
)
_OPTIONAL_ROUTERS = ("signatures", "handover", "reports", "tunnels")


def _include_routers(app: FastAPI) -> None:
    for name in _ROUTERS:
        app.include_router(importlib.import_module(f"app.api.routes.{name}").router)
    for name in _OPTIONAL_ROUTERS:
        mod_name = f"app.api.routes.{name}"
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name != mod_name:
                raise
            log.warning("router %s is not in this checkout; its endpoints are missing", mod_name)
            continue
        app.include_router(mod.router)


def _openapi_with_sentence_errors(app: FastAPI):
    """OpenAPI where every 422 is ``{"detail": str}`` (our handler turns FastAPI's list into a
    sentence, and the schema must say what is really sent), and every operation with a body
    documents 400 (unparseable body) and 413 (body over the cap)."""

    def openapi():
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)

        def error(description: str) -> dict:
            return {
                "description": description,
                "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorOut"}}},
            }

        for path_item in schema.get("paths", {}).values():
            for op in path_item.values():
                resp = op.get("responses", {})
                if "422" in resp:
                    resp["422"] = error("invalid fields, or no vehicle found in the image")
                if "requestBody" in op:
                    resp.setdefault("400", error("the body could not be parsed, or bad input"))
                    resp.setdefault("413", error("request body too large"))
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        comps.pop("HTTPValidationError", None)
        comps.pop("ValidationError", None)
        app.openapi_schema = schema
        return schema

    return openapi


def create_app(settings: Settings | None = None, runner: JobRunner | None = None) -> FastAPI:
    """A new app. ``settings`` default to the ``VMATCH_`` environment; ``runner`` to the
    embedded thread-pool job runner."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        services = Services.start(settings, runner=runner)
        if services.interrupted_jobs:
            log.warning("%d job(s) cut off by the last shutdown were marked failed", services.interrupted_jobs)
        app.state.services = services
        try:
            yield
        finally:
            services.close()

    # The API page (/docs, /redoc) from Swagger UI and ReDoc as installed with fastapi-offline:
    # no CDN, so it renders where no internet is reachable.
    app = FastAPIOffline(
        static_url="/static-docs",
        favicon_url="/static/favicon.svg",
        title="vmatch",
        version=VERSION,
        description="Vehicle matching and recognition: 3D model-driven relighting (Hou et al.). "
        'Errors answer `{"detail": sentence}`.',
        lifespan=lifespan,
    )
    install_error_handlers(app)
    _include_routers(app)
    app.openapi = _openapi_with_sentence_errors(app)

    if STATIC_DIR.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/", include_in_schema=False)
    def index():
        page = STATIC_DIR / "index.html"
        if page.is_file():
            return FileResponse(page, media_type="text/html")
        return RedirectResponse("/docs")

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon():
        return RedirectResponse("/static/favicon.svg", status_code=308)

    # Innermost first: a request sent with X-Progress-Id runs with its tracker (app.api.routes.progress);
    # an unexpected error answers one logged 500 and keeps the connection.
    app.add_middleware(ProgressIds)
    app.add_middleware(UnexpectedErrors)
    app.add_middleware(TrustedHosts, allowed=settings.trusted_hosts)
    # Outermost: the body cap runs before anything reads the body.
    app.add_middleware(BodySizeLimitMiddleware, max_bytes=settings.max_body_bytes)
    return app


# The default instance (``uvicorn app.main:app``); building it reads settings but opens nothing.
app = create_app()
