"""``GET /v1/progress/{id}``: where a running request is, and about how long it has left.

A client sends ``X-Progress-Id: <token>`` (8-64 of ``A-Z a-z 0-9 - _``; the viewer sends a
random UUID) with ``POST /v1/match``, ``/v1/fit``, ``/v1/recognize`` or an enrolment and polls
this endpoint meanwhile; ``ProgressIds`` (the middleware, added in app.main) opens the tracker
when the request's headers arrive, so a poll finds it while the upload is still coming in. The
stages, estimates and bounds: app.services.progress. A bad header answers 400 before the
request runs, an id still in use by a running request 409; a bad id in the path 422, an id this
process does not know (never sent, expired 300 s after its request ended, or sent to another
server process) 404.
"""

from __future__ import annotations

import json
import re
from typing import Annotated, Literal

from fastapi import APIRouter, Path
from pydantic import BaseModel, Field

from app.api.deps import ServicesDep
from app.schemas import error_responses
from app.services import progress
from engine.core.errors import NotFoundError

router = APIRouter(prefix="/v1", tags=["progress"])


class ProgressOut(BaseModel):
    """One request's progress. ``stage`` is the running stage's key (``fit``, ``views``, ...),
    ``upload`` before the service began, ``queued`` while it waits for a fitting slot, ``answer``
    after its last stage, ``done`` / ``failed`` once it ended; ``label`` says it in words.
    ``eta_ms``: the stages left by the running medians of this server's stage times (null
    before the service named its plan); ``measured`` False while some of them are still the
    documented defaults (app.services.progress.DEFAULT_MS)."""

    id: str
    kind: Literal["fit", "match", "recognize", "enrol"] | None
    state: Literal["running", "done", "failed"]
    stage: str
    label: str
    stages_done: int = Field(ge=0)
    stages_total: int = Field(ge=0)
    elapsed_ms: int = Field(ge=0)
    stage_elapsed_ms: int = Field(ge=0)
    eta_ms: int | None = Field(default=None, ge=0)
    measured: bool


IdPath = Annotated[
    str, Path(pattern=f"^{progress.PROGRESS_ID.pattern}$", description="the X-Progress-Id the request was sent with")
]


@router.get("/progress/{progress_id}", response_model=ProgressOut, responses=error_responses(404))
def get_progress(progress_id: IdPath, services: ServicesDep):
    """The stage a request sent with ``X-Progress-Id`` is in (n of m), its elapsed time and an
    estimate of the time left from the stage times measured on this server."""
    t = services.progress.get(progress_id)
    if t is None:
        raise NotFoundError(
            f"no request with progress id {progress_id!r} is known here: it has not started, ended over "
            f"{progress.KEEP_S:.0f} s ago, or went to another server process"
        )
    return t.snapshot()


class ProgressIds:
    """ASGI middleware: a request carrying ``X-Progress-Id`` runs with a tracker of its own
    (app.services.progress.attached), which ends with the request."""

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        raw = [v for k, v in scope.get("headers", ()) if k == progress.PROGRESS_HEADER.encode()]
        if not raw:
            await self.app(scope, receive, send)
            return
        pid = raw[0].decode("latin-1").strip()
        if len(raw) > 1 or not progress.PROGRESS_ID.fullmatch(pid):
            await _refuse(send, 400, "X-Progress-Id must be one token of 8 to 64 letters, digits, '-' or '_'.")
            return
        services = getattr(scope["app"].state, "services", None)
        tracker = services.progress.open(pid) if services is not None else None
        if services is not None and tracker is None:
            await _refuse(send, 409, f"the progress id {pid!r} belongs to a request still running; send a new one.")
            return
        kind = _kind_of(scope)
        if tracker is not None and kind is not None:
            tracker.begin(kind)  # an enrolment's service names its plan again, with its number of images
        status: list[int] = []

        async def sending(message) -> None:
            if message["type"] == "http.response.start":
                status.append(message["status"])
            await send(message)

        # A request answered 4xx/5xx ends "failed": its stage's time is not a typical one.
        with progress.attached(tracker, succeeded=lambda: bool(status) and status[0] < 400):
            await self.app(scope, receive, sending)


_KINDS = {"/v1/fit": "fit", "/v1/match": "match", "/v1/recognize": "recognize"}
_ENROL = re.compile(r"/v1/galleries/[^/]+/images")


def _kind_of(scope) -> str | None:
    """The plan of a POST by its path (app.services.progress.PLANS), None for any other request."""
    if scope.get("method") != "POST":
        return None
    path = scope.get("path", "").rstrip("/")
    return _KINDS.get(path) or ("enrol" if _ENROL.fullmatch(path) else None)


async def _refuse(send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
