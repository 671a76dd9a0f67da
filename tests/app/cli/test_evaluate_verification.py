"""``vmatch evaluate verification``: the contract's JSON on a small synthetic set, the report,
saving a calibration that ``vmatch match`` and the service then accept, one-line errors."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from engine.decision.calibration import load_calibration
from engine.evaluation.recognition_eval import METHODS
from engine.sim.galleries import paper_vehicles, simulate_gallery_set

pytestmark = pytest.mark.slow

IDS = ("v0", "v1", "v3")
IMAGES = 3


@pytest.fixture(autouse=True)
def _isolated(monkeypatch, tmp_path):
    monkeypatch.setenv("VMATCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("VMATCH_REPORTS_DIR", str(tmp_path / "reports"))


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    vs = [v for v in paper_vehicles() if v.vehicle_id.startswith(IDS)]
    return simulate_gallery_set(
        tmp_path_factory.mktemp("cli-ver") / "galleries",
        vehicles=vs,
        images_per_vehicle=IMAGES,
        size=(240, 180),
        seed=11,
    )


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fit-cache")


def _run(capsys, argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- smoke / feature


def test_prints_the_contract_json_writes_the_report_and_saves_a_calibration(capsys, small_set, cache_dir, tmp_path):
    cal_path = tmp_path / "cal" / "visible.json"
    code, out, err = _run(
        capsys,
        [
            "evaluate",
            "verification",
            small_set,
            "--out",
            tmp_path / "rep",
            "--cache-dir",
            cache_dir,
            "--save-calibration",
            cal_path,
        ],
    )
    assert code == 0, err
    j = json.loads(out)
    assert j["pairs"] == {"same": 9, "different": 9}  # 3 vehicles x C(3, 2) same pairs
    assert set(j["methods"]) == set(METHODS)
    for v in j["methods"].values():
        assert set(v) >= {"auc", "eer", "tar_at_far", "ece", "decision_error", "unsure_fraction"}
        assert set(v["tar_at_far"]) == {"0.01", "0.001"}
    assert j["methods"]["full"]["auc"] >= j["methods"]["no_illumination"]["auc"] - 0.05
    for f in ("index.html", "results.json", "roc.png", "reliability.png"):
        assert (tmp_path / "rep" / f).is_file()
    assert j["saved_calibration"] == str(cal_path)
    cal = load_calibration(cal_path, "visible")
    assert cal.source["pairs"] == j["pairs"] and cal.source["data"] == str(small_set)
    assert set(cal.methods) <= set(METHODS) and "full" in cal.methods
    # Measured again with the calibration just made: the file is accepted, numbers come out.
    code, out, err = _run(
        capsys,
        [
            "evaluate",
            "verification",
            small_set,
            "--out",
            tmp_path / "rep2",
            "--cache-dir",
            cache_dir,
            "--calibration",
            cal_path,
            "--methods",
            "full",
        ],
    )
    assert code == 0, err
    again = json.loads(out)
    assert again["calibration"]["in_force"] == "given" and set(again["methods"]) == {"full"}
    assert again["timings_s"]["fits_cached"] == len(IDS) * IMAGES


# --------------------------------------------------------------------------- exception


def test_a_calibration_of_the_other_spectrum_is_one_line(capsys, small_set, cache_dir, tmp_path):
    path = tmp_path / "nir.json"
    path.write_text(json.dumps({"spectrum": "nir", "methods": {"full": {"a": 0, "b": -1}}}))
    code, out, err = _run(
        capsys, ["evaluate", "verification", small_set, "--cache-dir", cache_dir, "--calibration", path]
    )
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "made for nir images" in err


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--calibration", "/nonexistent/cal.json"], "not found"),
        (["--same-at", "0.2", "--different-at", "0.5"], "below"),
        (["--methods", "telepathy"], "unknown method"),
    ],
)
def test_bad_options_are_one_line(capsys, small_set, extra, needle):
    code, _out, err = _run(capsys, ["evaluate", "verification", small_set, *extra])
    assert code == 2 and needle in err and "Traceback" not in err
