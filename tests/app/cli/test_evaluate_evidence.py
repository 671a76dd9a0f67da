"""The evidence options of ``vmatch evaluate recognition|verification`` (--evidence,
--no-evidence, --save-evidence): bad uses are one-line errors before any fitting, and the
help names them."""

from __future__ import annotations

import pytest

from app.cli import main
from engine.evidence.fusion import default_evidence


@pytest.fixture(autouse=True)
def _isolated(monkeypatch, tmp_path):
    monkeypatch.setenv("VMATCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("VMATCH_REPORTS_DIR", str(tmp_path / "reports"))


def _error(capsys, argv, words):
    code = main(argv)
    _, err = capsys.readouterr()
    assert code != 0 and words in err, err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("experiment", ["recognition", "verification"])
def test_exception_evidence_and_no_evidence_exclude_each_other(capsys, tmp_path, experiment):
    f = tmp_path / "ev.json"
    f.write_text(default_evidence("visible").dumps())
    _error(capsys, ["evaluate", experiment, str(tmp_path), "--evidence", str(f), "--no-evidence"], "exclude each other")


@pytest.mark.parametrize("experiment", ["recognition", "verification"])
def test_exception_missing_or_bad_evidence_file(capsys, tmp_path, experiment):
    _error(capsys, ["evaluate", experiment, str(tmp_path), "--evidence", str(tmp_path / "nope.json")], "not found")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "vmatch-evidence-1", "spectrum": "visible", "cues": {"nmd": {"a": 1, "b": 2}}}')
    _error(capsys, ["evaluate", experiment, str(tmp_path), "--evidence", str(bad)], "'b' must be <= 0")


def test_exception_save_evidence_into_a_folder(capsys, tmp_path):
    _error(capsys, ["evaluate", "verification", str(tmp_path), "--save-evidence", str(tmp_path)], "is a folder")


@pytest.mark.parametrize("experiment", ["recognition", "verification"])
def test_smoke_help_names_the_options(capsys, experiment):
    with pytest.raises(SystemExit):
        main(["evaluate", experiment, "--help"])
    out = capsys.readouterr().out
    assert "--evidence" in out and "--no-evidence" in out
    assert ("--save-evidence" in out) == (experiment == "verification")
