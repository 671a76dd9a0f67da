"""``vmatch evaluate recognition``: the whole experiment on a small synthetic set (JSON shape,
report files, full method >= baselines, cached rerun) and one-line errors for bad folders."""

from __future__ import annotations

import contextlib
import io
import json
import shutil

import cv2
import numpy as np
import pytest

from app.cli import main
from engine.evaluation.recognition_eval import METHODS
from engine.sim.galleries import paper_vehicles, simulate_gallery_set

pytestmark = pytest.mark.slow

# Confusers: same template in red / blue / red with a white roof, same silver on two templates.
SMALL_IDS = ("v0", "v1", "v2", "v3", "v4")
IMAGES = 3
REPORT_FILES = (
    "index.html",
    "results.json",
    "table.md",
    "similarity_full.png",
    "similarity_no_illumination.png",
    "recognition_vs_gallery_size.png",
    "cmc_k1.png",
)


@pytest.fixture(autouse=True)
def _isolated(monkeypatch, tmp_path):
    """Nothing lands in the user's cache or ./reports, whatever a test forgets to pass."""
    monkeypatch.setenv("VMATCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("VMATCH_REPORTS_DIR", str(tmp_path / "reports"))


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    vs = [v for v in paper_vehicles() if v.vehicle_id.startswith(SMALL_IDS)]
    return simulate_gallery_set(
        tmp_path_factory.mktemp("cli-rec") / "galleries",
        vehicles=vs,
        images_per_vehicle=IMAGES,
        size=(240, 180),
        seed=11,
    )


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fit-cache")


@pytest.fixture(scope="module")
def first_run(small_set, cache_dir, tmp_path_factory):
    """One cold run of the CLI (fits every image), shared by the feature tests."""
    out_dir = tmp_path_factory.mktemp("report") / "rec"
    buf_out, buf_err = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(buf_out), contextlib.redirect_stderr(buf_err):
        mp.setenv("VMATCH_CACHE_DIR", str(cache_dir))
        code = main(["evaluate", "recognition", str(small_set), "--out", str(out_dir)])
    assert code == 0, buf_err.getvalue()
    return json.loads(buf_out.getvalue()), out_dir


# --------------------------------------------------------------------------- feature


def test_json_has_the_contract_shape(first_run):
    res, out_dir = first_run
    assert list(res["methods"]) == list(METHODS)
    for name, m in res["methods"].items():
        assert list(m["rank1_by_gallery_size"]) == [str(k) for k in range(1, IMAGES)], name
        assert 0.0 <= m["comparable_pairs"] <= 1.0
        assert all(0.0 <= v <= 1.0 for v in m["rank1_by_gallery_size"].values())
        cmc = m["cmc_k1"]
        assert len(cmc) == 5 and all(a <= b + 1e-12 for a, b in zip(cmc, cmc[1:]))
        assert cmc[0] == pytest.approx(m["rank1_by_gallery_size"]["1"])
        assert cmc[-1] == 1.0  # 5 vehicles: always within the top five
    assert res["n_vehicles"] == len(SMALL_IDS) and res["n_images"] == len(SMALL_IDS) * IMAGES
    assert res["spectrum"] == "visible" and res["timings_s"]["fits_computed"] == res["n_images"]
    assert res["report"] == str(out_dir / "index.html")
    pc = res["pose_check"]  # the generated set's manifest says how the pose search did
    assert pc["images"] == res["n_images"] and 0 <= pc["model_right"] <= pc["fitted"] <= pc["images"]


def test_report_folder(first_run):
    res, out_dir = first_run
    for f in REPORT_FILES:
        assert (out_dir / f).is_file() and (out_dir / f).stat().st_size > 0, f
    for png in out_dir.glob("*.png"):
        img = cv2.imread(str(png))
        assert img is not None and min(img.shape[:2]) > 200, png
    page = (out_dir / "index.html").read_text()
    for f in REPORT_FILES[3:]:
        assert f"src='{f}'" in page
    data = json.loads((out_dir / "results.json").read_text())
    assert data["methods"] == res["methods"] and data["experiment"] == "recognition"
    assert len(data["nmd"]["full"]) == res["n_images"]


def test_full_method_beats_the_baselines_at_k1(first_run):
    m = {name: v["rank1_by_gallery_size"]["1"] for name, v in first_run[0]["methods"].items()}
    assert max(m.values()) >= 2 / len(SMALL_IDS), m  # well above chance: the pipeline works at all
    # Ties count as "not worse": rates averaged over gallery choices differ in the last bit.
    assert m["full"] >= m["average_texture"] - 1e-9, m
    assert m["full"] >= m["no_illumination"] - 1e-9, m


def test_rerun_uses_the_fit_cache(first_run, small_set, cache_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VMATCH_CACHE_DIR", str(cache_dir))
    code, out, err = _run(
        capsys,
        [
            "evaluate",
            "recognition",
            str(small_set),
            "--out",
            str(tmp_path / "again"),
            "--methods",
            "full,no_illumination",
        ],
    )
    assert code == 0, err
    res = json.loads(out)
    assert res["timings_s"]["fits_cached"] == res["n_images"] and res["timings_s"]["fits_computed"] == 0
    assert list(res["methods"]) == ["full", "no_illumination"]
    for name in res["methods"]:
        assert res["methods"][name] == first_run[0]["methods"][name]
    assert res["timings_s"]["fits"] < 0.5 * first_run[0]["timings_s"]["fits"]


def test_default_report_folder(small_set, cache_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VMATCH_CACHE_DIR", str(cache_dir))
    monkeypatch.setenv("VMATCH_REPORTS_DIR", str(tmp_path / "reports"))
    code, out, err = _run(capsys, ["evaluate", "recognition", str(small_set), "--methods", "no_illumination"])
    assert code == 0, err
    assert json.loads(out)["report"] == str(tmp_path / "reports" / "recognition-galleries" / "index.html")


def test_known_poses_ablation(small_set, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VMATCH_REPORTS_DIR", str(tmp_path / "reports"))
    code, out, err = _run(
        capsys, ["evaluate", "recognition", str(small_set), "--known-poses", "--methods", "average_texture"]
    )
    assert code == 0, err
    res = json.loads(out)
    assert res["poses"] == "known" and "pose_check" not in res and not res["failed_fits"]
    assert res["report"] == str(tmp_path / "reports" / "recognition-galleries-known-poses" / "index.html")
    assert "known poses" in (tmp_path / "reports" / "recognition-galleries-known-poses" / "index.html").read_text()


# --------------------------------------------------------------------------- exceptions


def _expect_error(capsys, argv, needle):
    code, out, err = _run(capsys, argv)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vmatch: error:") and needle in lines[0], err


def _copy(small_set, tmp_path):
    dst = tmp_path / "g"
    shutil.copytree(small_set, dst)
    return dst


def test_empty_folder(capsys, tmp_path):
    _expect_error(capsys, ["evaluate", "recognition", str(tmp_path)], "holds no vehicle folders")


def test_missing_folder(capsys, tmp_path):
    _expect_error(capsys, ["evaluate", "recognition", str(tmp_path / "nope")], "not found")


def test_gallery_with_one_image(capsys, tmp_path, small_set):
    g = _copy(small_set, tmp_path)
    for p in sorted((g / "v1_sedan_blue").glob("*.png"))[1:]:
        p.unlink()
    _expect_error(capsys, ["evaluate", "recognition", str(g)], "v1_sedan_blue holds only one image")


def test_non_image_file(capsys, tmp_path, small_set):
    g = _copy(small_set, tmp_path)
    (g / "v0_sedan_red" / "labels.csv").write_text("a,b\n")
    _expect_error(capsys, ["evaluate", "recognition", str(g)], "labels.csv is not a PNG or JPEG image")


def test_mixed_spectra(capsys, tmp_path, small_set):
    g = _copy(small_set, tmp_path)
    (g / "spectrum.txt").write_text("nir\n")  # but the images are colour
    _expect_error(capsys, ["evaluate", "recognition", str(g), "--no-cache"], "mixed spectra")
    (g / "spectrum.txt").write_text("visible\n")
    (g / "v3_compact_silver" / "spectrum.txt").write_text("nir\n")
    _expect_error(capsys, ["evaluate", "recognition", str(g)], "mixed spectra")


def test_grey_file_in_a_visible_set(capsys, tmp_path, small_set):
    g = _copy(small_set, tmp_path)
    p = sorted((g / "v0_sedan_red").glob("*.png"))[0]
    cv2.imwrite(str(p), np.full((60, 80), 128, np.uint8))
    _expect_error(capsys, ["evaluate", "recognition", str(g), "--no-cache"], "one-channel")


def test_known_poses_need_a_manifest(capsys, tmp_path, small_set):
    g = _copy(small_set, tmp_path)
    (g / "manifest.json").unlink()
    _expect_error(capsys, ["evaluate", "recognition", str(g), "--known-poses"], "known poses need")


def test_unknown_method(capsys, small_set):
    _expect_error(
        capsys, ["evaluate", "recognition", str(small_set), "--methods", "full,magic"], "unknown method(s) magic"
    )


def test_the_sets_boxes_are_used(first_run):
    res, _ = first_run
    assert res["boxes"] == "given"  # engine.sim.galleries writes boxes.json; the fits use it
    assert res["pose_check"]["model_right"] >= res["n_images"] - 3


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"v0_sedan_red/nope.png": [1, 2, 30, 20]}', "not an image of the set"),
        ('{"v0_sedan_red/v0_sedan_red_0.png": [200, 150, 100, 100]}', "lies outside its 240x180 image"),
    ],
)
def test_bad_boxes_file(capsys, tmp_path, small_set, content, message):
    g = _copy(small_set, tmp_path)
    (g / "boxes.json").write_text(content)
    _expect_error(capsys, ["evaluate", "recognition", str(g), "--no-cache"], message)
