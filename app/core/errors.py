"""Exception handlers: every error answers ``{"detail": "one sentence"}``.

Engine errors are the caller's fault: NotFoundError -> 404, ConflictError -> 409,
NoVehicleFound -> 422, other
InputError/VmatchError -> 400; RendererUnavailable -> 503 (the machine, not the request), and
ServiceBusy -> 503 with ``Retry-After`` (every fit slot taken and the queue full).
FastAPI's validation errors (422) are turned from a list into one sentence; a body that is
not JSON at all answers 400. Anything else is a bug: app.core.guards.UnexpectedErrors logs it
once with its traceback and answers 500 with a sentence, never a trace. Every sentence is
bounded: a word over ``MAX_WORD`` characters (a 3,000-character file name) is cut to its
first and last characters around "...", and the whole to ``MAX_DETAIL``.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.services.errors import ConflictError
from app.services.fit_gate import ServiceBusy
from engine.core.errors import NotFoundError, NoVehicleFound, RendererUnavailable, VmatchError

log = logging.getLogger("vmatch.api")


def status_for(exc: VmatchError) -> int:
    if isinstance(exc, NotFoundError):
        return 404
    if isinstance(exc, ConflictError):
        return 409
    if isinstance(exc, NoVehicleFound):
        return 422
    if isinstance(exc, (RendererUnavailable, ServiceBusy)):
        return 503
    return 400


MAX_WORD = 80
MAX_DETAIL = 600


def _short(word: str) -> str:
    return word if len(word) <= MAX_WORD else f"{word[:50]}...{word[-20:]}"


def bounded(text: str) -> str:
    """One line with no echo of unbounded input (see the module docstring); the CLI's errors too."""
    text = " ".join(_short(w) for w in str(text).split())
    return text if len(text) <= MAX_DETAIL else text[: MAX_DETAIL - 3] + "..."


def _sentence(text: str) -> str:
    text = bounded(text) or "the request could not be handled"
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
        headers = {"Retry-After": str(exc.retry_after_s)} if isinstance(exc, ServiceBusy) else None
        return JSONResponse({"detail": _sentence(str(exc))}, status_code=status_for(exc), headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_request: Request, exc: RequestValidationError):
        if any(e.get("type") == "json_invalid" for e in exc.errors()):
            return JSONResponse({"detail": "The request body is not valid JSON."}, status_code=400)
        return JSONResponse({"detail": _sentence(validation_sentence(exc))}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException):
        detail = exc.detail if isinstance(exc.detail, str) else "The request could not be handled."
        return JSONResponse(
            {"detail": _sentence(detail)}, status_code=exc.status_code, headers=getattr(exc, "headers", None)
        )
