"""``vmatch signature``, ``vmatch handover`` and ``vmatch evaluate handover``."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from app.cli import main


def _run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_signature_prints_the_four_profiles(shared_data, capsys):
    img = shared_data / "cycles-dev" / "tunnel" / "cam1" / "tv11907.png"
    rc, out, _ = _run(capsys, "signature", str(img), "--length", "64")
    assert rc == 0
    sig = json.loads(out)
    assert list(sig) == ["vertical", "horizontal", "diagonal", "antidiagonal"]
    assert all(len(v) == 64 and all(0 <= x <= 1 for x in v) for v in sig.values())


def test_handover_matches_the_cycles_dev_tunnel(shared_data, capsys):
    """The paper's method, unchanged behind --method jelaca."""
    root = shared_data / "cycles-dev" / "tunnel"
    rc, out, _ = _run(
        capsys, "handover", str(root), "--method", "jelaca", "--directions", "4", "--speed-tolerance", "0.3"
    )
    assert rc == 0
    res = json.loads(out)
    assert set(res) == {"assignments", "unmatched"}
    assert len(res["assignments"]) + len(res["unmatched"]) == 30
    assert sum(a["template"] == a["candidate"] for a in res["assignments"]) >= 16  # measured 19
    assert all(0 < a["score"] <= 2.0 for a in res["assignments"])
    candidates = [a["candidate"] for a in res["assignments"]]
    assert len(candidates) == len(set(candidates))


def test_default_fused_method_beats_the_paper_on_cycles_dev(shared_data, capsys):
    root = shared_data / "cycles-dev" / "tunnel"
    rc, out, _ = _run(capsys, "handover", str(root))
    assert rc == 0
    res = json.loads(out)
    assert {"assignments", "unmatched"} <= set(res)
    fused = sum(a["template"] == a["candidate"] for a in res["assignments"])
    rc, out, _ = _run(capsys, "handover", str(root), "--method", "jelaca")
    paper = sum(a["template"] == a["candidate"] for a in json.loads(out)["assignments"])
    assert fused > paper  # measured 24 against 19 of 30
    assert all(0 <= a["confidence"] <= 1 and a["stage"] in (1, 2) for a in res["assignments"])
    # issue 25: each decision's evidence, so a wrong one can be traced
    assert all(
        {"timing_z", "signature_score", "rerank_nats", "margin_nats"} <= set(a["evidence"]) for a in res["assignments"]
    )
    st = res["fused"]["stages"]
    assert st["stage1"] + st["stage2"] == 30
    candidates = [a["candidate"] for a in res["assignments"]]
    assert len(candidates) == len(set(candidates))


def test_unknown_method_is_one_line(shared_data, capsys):
    rc, out, err = _run(capsys, "handover", str(shared_data / "cycles-dev" / "tunnel"), "--method", "best")
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and "jelaca" in err


def test_tight_gates_leave_templates_unmatched(shared_data, capsys):
    root = shared_data / "cycles-dev" / "tunnel"
    rc, out, _ = _run(
        capsys, "handover", str(root), "--v-min", "125", "--v-max", "130", "--speed-tolerance", "0", "--directions", "2"
    )
    assert rc == 0
    res = json.loads(out)
    assert len(res["unmatched"]) >= 25  # speeds are 60-110 km/h: almost nothing implies 125-130


@pytest.mark.slow
def test_evaluate_handover_writes_the_report(shared_data, tmp_path, capsys):
    root = shared_data / "cycles-dev" / "tunnel"
    rc, out, _ = _run(
        capsys,
        "evaluate",
        "handover",
        str(root),
        "--out",
        str(tmp_path),
        "--methods",
        "correlation_2d,signatures_2,signatures_4",
    )
    assert rc == 0
    res = json.loads(out)
    assert set(res["methods"]) == {"correlation_2d", "signatures_2", "signatures_4"}
    assert all(set(v) == {"accuracy", "ms_per_pair"} for v in res["methods"].values())
    assert (tmp_path / "fig4_correlations.png").is_file() and (tmp_path / "table.html").is_file()


def _one_line_exit_2(capsys, *argv):
    rc, out, err = _run(capsys, *argv)
    assert rc == 2, err
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("vmatch: error:")
    return err


def test_bad_input_one_line_exit_2(shared_data, tmp_path, capsys):
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((5, 5), np.uint8))
    assert "8 pixels" in _one_line_exit_2(capsys, "signature", str(tiny))
    _one_line_exit_2(capsys, "signature", str(tmp_path / "missing.png"))
    _one_line_exit_2(capsys, "signature", str(shared_data / "vehicle-rear" / "car1_1.png"), "--length", "3")
    (tmp_path / "notimage.png").write_text("hello")
    _one_line_exit_2(capsys, "signature", str(tmp_path / "notimage.png"))
    root = shared_data / "cycles-dev" / "tunnel"
    _one_line_exit_2(capsys, "handover", str(root), "--directions", "3")
    _one_line_exit_2(capsys, "handover", str(root), "--v-min", "nan")
    _one_line_exit_2(capsys, "handover", str(root), "--v-min", "100", "--v-max", "50")
    _one_line_exit_2(capsys, "handover", str(tmp_path / "nowhere"))
    _one_line_exit_2(capsys, "evaluate", "handover", str(root), "--methods", "magic")


@pytest.mark.parametrize("timing", ["[1, 2", '{"vehicles": {"x": {"t_exit_cam1": 1}}}'])
def test_bad_timing_json_one_line_exit_2(tmp_path, capsys, timing):
    for cam in ("cam1", "cam2"):
        (tmp_path / cam).mkdir()
        cv2.imwrite(str(tmp_path / cam / "v1.png"), np.full((30, 40), 90, np.uint8))
    (tmp_path / "timing.json").write_text(timing)
    _one_line_exit_2(capsys, "handover", str(tmp_path))
