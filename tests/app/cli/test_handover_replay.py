"""``vmatch handover replay DIR``: a handover folder streamed to a running server."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.main import create_app
from tests.app.live import ThreadServer


def _run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.slow
def test_replay_streams_the_folder_and_the_server_matches_it(settings, shared_data, capsys):
    root = shared_data / "cycles-dev" / "tunnel"
    with ThreadServer(create_app(settings)) as srv:
        rc, out, err = _run(capsys, "handover", "replay", str(root), "--rate", "0", "--server", srv.url)
        assert rc == 0, err
        res = json.loads(out)
        assert res["events"] == 60 and res["matches"] >= 25
        assert res["correct"] >= 20  # measured 24 of 30, as the batch fused method
        assert res["viewer"].endswith(f"/static/tunnel.html?id={res['tunnel']}")
        import httpx

        info = httpx.get(f"{srv.url}/v1/tunnels/{res['tunnel']}").json()
        assert [c["id"] for c in info["cameras"]] == ["cam1", "cam2"] and info["events"] == 60


@pytest.mark.parametrize(
    "argv",
    [
        ("replay", "/nonexistent", "--server", "http://127.0.0.1:9"),
        ("replay", "{root}", "--server", "http://127.0.0.1:9"),
        ("replay", "{root}", "--rate", "-1"),
        ("{root}", "extra"),
    ],
)
def test_replay_mistakes_are_one_line(shared_data, capsys, argv):
    root = str(shared_data / "cycles-dev" / "tunnel")
    rc, out, err = _run(capsys, "handover", *(a.replace("{root}", root) for a in argv))
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
