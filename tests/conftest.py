"""Shared test fixtures: paths to ../shared/data and a temporary data folder for the app."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("VMATCH_SHARED_DATA", ROOT.parent / "shared" / "data"))
# Starlette's TestClient sends "Host: testserver"; the service answers only loopback names by
# default (app.core.guards), so the tests' apps also answer to it. tests/app/core/test_guards.py
# checks the default itself (allowed_hosts=None).
os.environ.setdefault("VMATCH_ALLOWED_HOSTS", "testserver,localhost,127.0.0.1,::1,[::1]")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared test data not found at {SHARED_DATA}")
    return SHARED_DATA
