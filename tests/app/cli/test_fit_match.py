"""``vmatch fit`` and ``vmatch match`` through a real subprocess (exit codes, JSON, files)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.imageio import write_png
from engine.core.sh import direction_from_angles, sh_from_light
from engine.sim.synth import render_image
from engine.templates.registry import get_template
from engine.templates.shape import stretched

ROOT = Path(__file__).resolve().parents[3]


def vmatch(*args, timeout=180):
    return subprocess.run(
        [sys.executable, "-m", "app", *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_fit")
    K = Intrinsics.default(320, 240)
    poses = {}
    for name, az, light, spectrum in (
        ("ref", 30, (20, 50), "visible"),
        ("tgt", 75, (150, 30), "visible"),
        ("nir", 40, (30, 40), "nir"),
    ):
        C = 3 if spectrum == "visible" else 1
        sh = np.repeat(sh_from_light(direction_from_angles(*light), 1.0, 0.2), C, axis=0)
        pose = look_at(az, 15, 9.0)
        alb = (0.6, 0.15, 0.1) if C == 3 else (0.5,)
        s = render_image(get_template("sedan"), pose, K, alb, sh, background="clutter", noise_std=0.003)
        write_png(d / f"{name}.png", s.image)
        poses[name] = json.dumps({"R": pose.R.tolist(), "t": pose.t.tolist()})
    # A sedan 1.4x its height, for the adapted shape.
    tall = render_image(
        stretched(get_template("sedan"), 1.4),
        look_at(40, 12, 9.0),
        K,
        (0.6, 0.2, 0.1),
        np.repeat(sh_from_light(direction_from_angles(30, 40), 1.0, 0.25), 3, axis=0),
        background="clutter",
        noise_std=0.003,
    )
    write_png(d / "tall.png", tall.image)
    poses["tall_bbox"] = ",".join(str(v) for v in tall.gbuf.bbox)
    (d / "empty.png").write_bytes(b"")
    write_png(d / "blank.png", np.full((240, 320, 3), 0.4, np.float32))  # nothing to fit
    write_png(d / "tiny.png", np.full((20, 24, 3), 0.4, np.float32))
    (d / "notes.png").write_text("not an image")
    return d, poses


def _one_line_error(r):
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("vmatch: error:"), r.stderr
    return lines[0]


@pytest.mark.slow
def test_fit_with_model_and_pose_prints_the_fit_and_writes_previews(scene, tmp_path):
    d, poses = scene
    r = vmatch("fit", d / "ref.png", "--model", "sedan", "--pose", poses["ref"], "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert set(j) == {
        "model",
        "model_scores",
        "pose",
        "intrinsics",
        "chamfer_px",
        "albedo",
        "sh",
        "spectrum",
        "bbox",
        "timings_ms",
        "category",
        "shape",
        "confidence",
        "candidates",
        "template_views",
        "paint",
        "front_rear",
    }
    assert j["category"] == "sedan" and len(j["shape"]["dimensions_m"]) == 3
    assert j["model"] == "sedan" and j["model_scores"] == {}
    assert np.allclose(j["albedo"], [0.6, 0.15, 0.1], rtol=0.02)
    for name in ("overlay.png", "rerendered.png", "albedo.png"):
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.slow
def test_fit_adapted_shape_finds_the_height(scene):
    d, poses = scene
    r = vmatch("fit", d / "tall.png", "--model", "sedan", "--bbox", poses["tall_bbox"], "--adapted-shape")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["shape"]["params"]["height_scale"] == 1.4


@pytest.mark.slow
def test_fit_nir_with_intrinsics(scene):
    d, poses = scene
    r = vmatch(
        "fit",
        d / "nir.png",
        "--spectrum",
        "nir",
        "--model",
        "sedan",
        "--pose",
        poses["nir"],
        "--intrinsics",
        "384,384,159.5,119.5",
    )
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["spectrum"] == "nir" and len(j["albedo"]) == 1 and len(j["sh"]) == 1
    assert j["albedo"][0] == pytest.approx(0.5, rel=0.03)


@pytest.mark.slow
def test_match_prints_nmd_and_both_fits(scene, tmp_path):
    d, poses = scene
    r = vmatch(
        "match",
        d / "ref.png",
        d / "tgt.png",
        "--reference-model",
        "sedan",
        "--reference-pose",
        poses["ref"],
        "--target-model",
        "sedan",
        "--target-pose",
        poses["tgt"],
        "--out",
        tmp_path,
    )
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert {"nmd", "decision", "p_same", "residuals", "calibration", "reference", "target"} <= set(j)
    assert 0 <= j["nmd"] < 0.1 and j["common_pixels"] > 500
    from engine.decision.calibration import default_calibration

    # Known poses (confidence 1): the packaged calibration's answer for this NMD.
    assert {k: j[k] for k in ("p_same", "decision")} == default_calibration("visible").answer(j["nmd"], 1.0, 1.0)
    assert j["calibration"]["spectrum"] == "visible" and j["residuals"]["most_different"] is not None
    assert j["reference"]["pose"]["azimuth_deg"] == pytest.approx(30)
    assert j["target"]["pose"]["azimuth_deg"] == pytest.approx(75)
    for name in ("relit.png", "target_rerendered.png", "residual.png"):
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.slow
def test_match_with_a_calibration_file(scene, tmp_path):
    d, poses = scene
    cal = {
        "spectrum": "visible",
        "methods": {"full": {"a": -8.0, "b": -4.0, "gamma": 1.0, "prior": 0.5}},
        "thresholds": {"same": 0.9, "different": 0.1},
        "source": {"data": "hand-made"},
    }
    (tmp_path / "cal.json").write_text(json.dumps(cal))
    r = vmatch(
        "match",
        d / "ref.png",
        d / "tgt.png",
        "--reference-model",
        "sedan",
        "--reference-pose",
        poses["ref"],
        "--target-model",
        "sedan",
        "--target-pose",
        poses["tgt"],
        "--calibration",
        tmp_path / "cal.json",
    )
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["decision"] == "same" and j["p_same"] > 0.9 and j["calibration"]["data"] == "hand-made"


@pytest.mark.parametrize(
    "content,needle",
    [
        (None, "not found"),
        ("{oops", "not valid JSON"),
        ('{"spectrum": "nir", "methods": {"full": {"a": 0, "b": -1}}}', "made for nir images, not visible"),
    ],
)
@pytest.mark.slow
def test_a_bad_calibration_file_is_one_line(scene, tmp_path, content, needle):
    d, _ = scene
    path = tmp_path / "cal.json"
    if content is not None:
        path.write_text(content)
    r = vmatch("match", d / "ref.png", d / "tgt.png", "--calibration", path)
    assert needle in _one_line_error(r)


@pytest.mark.parametrize(
    "args,needle",
    [
        (["fit", "{d}/empty.png", "--model", "sedan", "--pose", "{ref}"], "empty"),
        (["fit", "{d}/notes.png", "--model", "sedan", "--pose", "{ref}"], "not a readable image"),
        (["fit", "{d}/missing.png"], "not found"),
        (["fit", "{d}/ref.png", "--model", "hovercraft", "--pose", "{ref}"], "hovercraft"),
        (["fit", "{d}/ref.png", "--model", "sedan", "--pose", '{{"R": [1, 2'], "JSON"),
        (["fit", "{d}/ref.png", "--pose", "{ref}"], "needs a model"),
        (["fit", "{d}/ref.png", "--model", "sedan", "--pose", "{ref}", "--bbox", "1,2,3"], "bbox"),
        (
            [
                "match",
                "{d}/ref.png",
                "{d}/tgt.png",
                "--reference-model",
                "sedan",
                "--reference-pose",
                "{ref}",
                "--target-model",
                "sedan",
                "--target-pose",
                "not json",
            ],
            "JSON",
        ),
        (["match", "{d}/ref.png", "{d}/tgt.png", "--method", "telepathy"], "method"),
        # The fit's own refusals: nothing vehicle-like, a box off the image, an image too small.
        (["fit", "{d}/blank.png"], "no vehicle found"),
        (["fit", "{d}/ref.png", "--bbox", "400,300,40,30"], "outside"),
        (["fit", "{d}/tiny.png"], "pixels"),
    ],
)
@pytest.mark.slow
def test_user_mistakes_are_one_line_exit_2(scene, args, needle):
    d, poses = scene
    r = vmatch(*[a.format(d=d, ref=poses["ref"]) for a in args])
    assert needle in _one_line_error(r)


@pytest.mark.slow
def test_match_end_to_end_without_models_or_poses(scene):
    """Model choice and pose search (engine.pose.search) on both images, then relighting."""
    d, _ = scene
    r = vmatch("match", d / "ref.png", d / "tgt.png")
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["reference"]["model"] in ("sedan", "compact") and j["target"]["model"] in ("sedan", "compact")
    assert len(j["reference"]["model_scores"]) == 5
    assert j["nmd"] is not None and j["nmd"] < 0.2
