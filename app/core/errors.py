"""Exception handlers: every error answers ``{"detail": "one sentence"}``.

Engine errors are the caller's fault: NotFoundError -> 404, ConflictError -> 409,
NoVehicleFound -> 422, other
InputError/VmatchError -> 400; RendererUnavailable -> 503 (the machine, not the request).
FastAPI's validation errors (422) are turned from a list into one sentence. Anything else
is a bug: it is logged with its traceback and answers 500 with a sentence, never a trace.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.services.errors import ConflictError
from engine.core.errors import NotFoundError, NoVehicleFound, RendererUnavailable, VmatchError

log = logging.getLogger("vmatch.api")


def status_for(exc: VmatchError) -> int:
    if isinstance(exc, NotFoundError):
        return 404
    if isinstance(exc, ConflictError):
        return 409
    if isinstance(exc, NoVehicleFound):
        return 422
    if isinstance(exc, RendererUnavailable):
        return 503
    return 400


def _sentence(text: str) -> str:
    text = " ".join(str(text).split()) or "the request could not be handled"
    return text[0].upper() + text[1:] if text[0].islower() else text


def validation_sentence(exc: RequestValidationError) -> str:
    """FastAPI's list of validation problems as one sentence, e.g.
    "Field 'spectrum' (form): Input should be 'visible' or 'nir'."."""
    parts = []
    for err in exc.errors()[:3]:
        loc = [str(x) for x in err.get("loc", ())]
        where = loc[0] if loc else "request"
        field = ".".join(loc[1:]) or where
        msg = str(err.get("msg", "is invalid"))
        if where == "body" and not loc[1:]:
            parts.append(f"request body: {msg}")
        else:
            parts.append(f"field '{field}' ({where}): {msg}")
    if not parts:
        return "The request is invalid."
    return _sentence("; ".join(parts)) + "."


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(VmatchError)
    async def _vmatch_error(_request: Request, exc: VmatchError):
        return JSONResponse({"detail": _sentence(str(exc))}, status_code=status_for(exc))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_request: Request, exc: RequestValidationError):
        return JSONResponse({"detail": validation_sentence(exc)}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException):
        detail = exc.detail if isinstance(exc.detail, str) else "The request could not be handled."
        return JSONResponse({"detail": _sentence(detail)}, status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "The server hit an unexpected error; it is logged and the "
                                       "server keeps running."}, status_code=500)
