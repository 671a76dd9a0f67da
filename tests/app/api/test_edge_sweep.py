"""Every operation's every number at its extremes (tests/app/edge_sweep.py) against a served
app, on SQLite and on PostgreSQL: no answer 5xx, none slower than 30 s, nothing logged as an
unexpected error. (It found a 500 from a signature value of -2^63 - 1, and one from a cursor of
2^63 - 1 on PostgreSQL's 32-bit sequence columns.)"""

from __future__ import annotations

import logging

import httpx
import pytest

from tests.app.edge_sweep import sweep
from tests.app.live import ThreadServer

pytestmark = pytest.mark.slow


def test_no_number_makes_a_5xx_or_a_hang(settings, caplog):
    from app.main import create_app

    with ThreadServer(create_app(settings)) as srv, caplog.at_level(logging.ERROR, logger="vmatch"):
        schema = httpx.get(f"{srv.url}/openapi.json").json()
        sw = sweep(srv.url, schema)
    assert sw.n > 900  # every operation was reached
    assert sw.bad == [] and sw.slow == []
    assert not [r for r in caplog.records if "unexpected error" in r.getMessage()]
