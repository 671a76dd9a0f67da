"""FastAPI dependencies, as ``Annotated`` aliases: ``ServicesDep``, ``SessionDep``,
``SettingsDep`` and ``ApiKeyDep`` (the X-API-Key check of mutating calls)."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, Response, Security
from fastapi.security import APIKeyHeader
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.services.container import Services


def get_services(request: Request) -> Services:
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_settings_dep(services: ServicesDep) -> Settings:
    return services.settings


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]


def get_session(services: ServicesDep) -> Iterator[Session]:
    with services.sessions() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_session)]

api_key_header = APIKeyHeader(
    name="X-API-Key",
    auto_error=False,
    scheme_name="ApiKey",
    description="Required on POST/DELETE of galleries and images when the server runs with VMATCH_API_KEY.",
)


def require_api_key(settings: SettingsDep, key: Annotated[str | None, Security(api_key_header)] = None) -> None:
    expected = settings.api_key
    if not expected:
        return
    # compare_digest: the time taken does not tell how much of a guessed key was right.
    if key is None or not hmac.compare_digest(key.encode("utf-8", "replace"), expected.encode("utf-8")):
        raise HTTPException(
            status_code=401, detail="This call needs a valid X-API-Key header.", headers={"WWW-Authenticate": "ApiKey"}
        )


ApiKeyDep = Depends(require_api_key)


def queue_wait_header(response: Response, services: Services, answer):
    """Put how long this request waited for a fit slot (app.services.fit_gate) in the
    ``X-Queue-Wait-Ms`` header; returns ``answer``. A request that waited behind 4 others of
    7 s each on 2 slots shows about 14000."""
    response.headers["X-Queue-Wait-Ms"] = f"{1e3 * services.fit_gate.last_wait_s():.0f}"
    services.fit_gate.reset_wait()
    return answer
