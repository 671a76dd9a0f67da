"""Property-based API test: schemathesis generates requests from /openapi.json and checks that
no answer is a server error or breaks the documented schema (status code, content type, body).

Bounded: 25 examples per operation. Endpoints that fit images get random bytes as images,
which the upload checks refuse in microseconds, so no heavy fit runs.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis import GenerationMode
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

pytestmark = pytest.mark.slow

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


def _app():
    """An app on a throw-away data folder (schemathesis starts its lifespan once and keeps it)."""
    from app.core.config import Settings
    from app.main import create_app

    folder = Path(tempfile.mkdtemp(prefix="vmatch-schemathesis-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return create_app(Settings(data_dir=folder, job_workers=1, api_key=None, database_url=None))


# Built at import: schemathesis' lazy fixture loader does not run under this pytest version.
schema = schemathesis.openapi.from_asgi("/openapi.json", _app())
# Valid and invalid requests alike: an invalid one must be a documented 4xx, never a 5xx.
schema.config.generation.update(modes=[GenerationMode.POSITIVE, GenerationMode.NEGATIVE])


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_answers_match_the_schema(case):
    case.call_and_validate(checks=CHECKS)
