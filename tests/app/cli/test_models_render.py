"""``vmatch models`` and ``vmatch render``: JSON shapes, pixels where the pose says, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from engine.core.camera import Intrinsics, Pose, project
from engine.templates.registry import CATEGORIES, get_template

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(autouse=True)
def _no_user_templates(monkeypatch):
    monkeypatch.delenv("VMATCH_TEMPLATES_DIR", raising=False)


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _render(capsys, tmp_path, *extra, model="sedan", az=30, el=10, dist=12, size=(320, 240)):
    png = tmp_path / "r.png"
    argv = [
        "render",
        model,
        "--azimuth",
        str(az),
        "--elevation",
        str(el),
        "--distance",
        str(dist),
        "--width",
        str(size[0]),
        "--height",
        str(size[1]),
        "--out",
        str(png),
        *extra,
    ]
    code, out, err = _run(capsys, argv)
    assert code == 0, err
    return json.loads(out), png


# ---- smoke -----------------------------------------------------------------------------


def test_models_lists_the_five_templates(capsys):
    code, out, _ = _run(capsys, ["models"])
    assert code == 0
    rows = json.loads(out)
    assert [r["id"] for r in rows] == list(CATEGORIES)
    for r in rows:
        assert set(r) >= {"id", "category", "triangles", "dimensions_m"}
        assert r["triangles"] == get_template(r["id"]).render.n_triangles
        assert len(r["dimensions_m"]) == 3 and all(x > 1 for x in r["dimensions_m"])


def test_render_prints_pose_and_intrinsics(capsys, tmp_path):
    res, png = _render(capsys, tmp_path)
    assert png.is_file()
    pose = res["pose"]
    assert set(pose) >= {"R", "t", "azimuth_deg", "elevation_deg", "distance_m"}
    assert pose["azimuth_deg"] == pytest.approx(30) and pose["elevation_deg"] == pytest.approx(10)
    assert pose["distance_m"] == pytest.approx(12)
    assert res["intrinsics"] == {"fx": 384.0, "fy": 384.0, "cx": 159.5, "cy": 119.5}


# ---- feature ---------------------------------------------------------------------------


@pytest.mark.parametrize("model,az,el", [("sedan", 30, 10), ("truck", 200, 25), ("pickup", 90, 5)])
def test_vehicle_pixels_are_where_the_pose_says(capsys, tmp_path, model, az, el):
    res, png = _render(capsys, tmp_path, model=model, az=az, el=el, dist=2.4 * get_template(model).dimensions_m[0])
    img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert img.shape == (240, 320, 3)
    ys, xs = np.nonzero(img.max(axis=2) > 0)  # black background
    pose = Pose.from_dict(res["pose"])
    K = Intrinsics(**res["intrinsics"], width=320, height=240)
    uv, z = project(get_template(model).render.vertices, pose, K)
    assert (z > 0).all()
    lo, hi = uv.min(0), uv.max(0)
    # Pixel centres covered by the mesh lie within half a pixel of the projected extremes.
    assert abs(xs.min() - lo[0]) <= 1.5 and abs(xs.max() - hi[0]) <= 1.5
    assert abs(ys.min() - lo[1]) <= 1.5 and abs(ys.max() - hi[1]) <= 1.5
    # The camera looks at the vehicle's centre: the centre projects to the image centre.
    c, _ = project([[0, 0, get_template(model).dimensions_m[2] / 2]], pose, K)
    assert np.allclose(c[0], (159.5, 119.5), atol=1e-6)


def test_render_nir_is_one_channel_with_given_sh(capsys, tmp_path):
    sh = [[1.5, 0, -0.5, 0, 0, 0, 0, 0, 0]]
    res, png = _render(capsys, tmp_path, "--spectrum", "nir", "--albedo", "0.5", "--sh", json.dumps(sh))
    img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert img.ndim == 2
    assert res["spectrum"] == "nir" and res["sh"] == sh and res["albedo"] == [0.5]


def test_render_light_options_change_the_shading(capsys, tmp_path):
    _, a = _render(capsys, tmp_path, "--light-azimuth", "0", "--light-elevation", "10")
    ia = cv2.imread(str(a)).astype(int)
    _, b = _render(capsys, tmp_path, "--light-azimuth", "180", "--light-elevation", "10")
    ib = cv2.imread(str(b)).astype(int)
    mask = ia.max(2) > 0
    assert np.abs(ia - ib)[mask].mean() > 5


def test_render_gbuffers_and_options(capsys, tmp_path):
    gdir = tmp_path / "g"
    res, png = _render(
        capsys,
        tmp_path,
        "--background",
        "clutter",
        "--noise",
        "0.02",
        "--shadow",
        "--highlight",
        "0.3",
        "--blur",
        "0.8",
        "--seed",
        "3",
        "--gbuffer-out",
        str(gdir),
    )
    mask = cv2.imread(str(gdir / "mask.png"), cv2.IMREAD_UNCHANGED) > 0
    part = cv2.imread(str(gdir / "part.png"), cv2.IMREAD_UNCHANGED)
    normals = np.load(gdir / "normals.npy")
    assert normals.shape == (240, 320, 3) and normals.dtype == np.float32
    assert set(np.unique(part[mask]).tolist()) <= {0, 1, 2, 3} and (part[~mask] == 255).all()
    x, y, w, h = res["bbox"]
    ys, xs = np.nonzero(mask)
    assert (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1) == (x, y, w, h)
    # Clutter: the background is not black any more.
    img = cv2.imread(str(png))
    assert img[~mask].mean() > 20


def test_render_fx_option(capsys, tmp_path):
    res, _ = _render(capsys, tmp_path, "--fx", "500")
    assert res["intrinsics"] == {"fx": 500.0, "fy": 500.0, "cx": 159.5, "cy": 119.5}
    res, _ = _render(capsys, tmp_path, "--intrinsics", "400,410,150,110")
    assert res["intrinsics"] == {"fx": 400.0, "fy": 410.0, "cx": 150.0, "cy": 110.0}


# ---- exception -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--sh", "[[1,2,3]]"], "9 numbers"),
        (["--sh", "{not json"], "not valid JSON"),
        (["--sh", "[[1,0,0,0,0,0,0,0,0],[1,0,0,0,0,0,0,0,0]]"], "9 numbers"),
        (["--albedo", "0.5,x,0.1"], "albedo"),
        (["--albedo", "0.5,0.1"], "albedo"),
        (["--albedo", "2,0,0"], "between 0 and 1"),
        (["--sh", "[[1,0,0,0,0,0,0,0,0]]", "--ambient", "0.2"], "either --sh"),
        (["--fx", "500", "--intrinsics", "1,1,1,1"], "either --intrinsics"),
        (["--intrinsics", "1,2,3"], "intrinsics"),
        (["--noise", "-1"], "noise"),
        (["--elevation", "95"], "elevation"),
    ],
)
def test_render_bad_input_is_one_line_exit_2(capsys, tmp_path, extra, needle):
    argv = [
        "render",
        "sedan",
        "--azimuth",
        "30",
        "--elevation",
        "10",
        "--distance",
        "12",
        "--width",
        "160",
        "--height",
        "120",
        "--out",
        str(tmp_path / "x.png"),
        *extra,
    ]
    code, out, err = _run(capsys, argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err
    assert not (tmp_path / "x.png").exists()


def test_unknown_model_exit_2(capsys, tmp_path):
    code, _, err = _run(
        capsys,
        ["render", "bus", "--azimuth", "0", "--elevation", "0", "--distance", "9", "--out", str(tmp_path / "x.png")],
    )
    assert code == 2 and "unknown model 'bus'" in err and len(err.strip().splitlines()) == 1


def test_vehicle_outside_the_image_exit_2(capsys, tmp_path):
    code, _, err = _run(
        capsys,
        [
            "render",
            "sedan",
            "--azimuth",
            "0",
            "--elevation",
            "0",
            "--distance",
            "9",
            "--width",
            "160",
            "--height",
            "120",
            "--intrinsics",
            "100,100,5000,60",
            "--out",
            str(tmp_path / "x.png"),
        ],
    )
    assert code == 2 and "not in the image" in err


@pytest.mark.slow
def test_subprocess_errors_have_no_traceback(tmp_path):
    exe = ROOT / ".venv" / "bin" / "vmatch"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "app"]
    p = subprocess.run(
        cmd
        + [
            "render",
            "sedan",
            "--azimuth",
            "0",
            "--elevation",
            "0",
            "--distance",
            "9",
            "--sh",
            "[1, 2",
            "--out",
            str(tmp_path / "x.png"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
