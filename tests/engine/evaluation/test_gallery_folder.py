"""The galleries folder: layout, spectrum rule, unreadable files, known poses from manifests."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from engine.core.errors import InputError, NotFoundError
from engine.evaluation import gallery_folder as gf

# --------------------------------------------------------------------------- gallery folder


def _write(path, img):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), img)


def _colour(seed=0):
    return np.random.default_rng(seed).integers(0, 255, (48, 64, 3), dtype=np.uint8)


def _folder(tmp_path, n_vehicles=2, n_images=2, img=None):
    for v in range(n_vehicles):
        for k in range(n_images):
            _write(tmp_path / f"car{v}" / f"{k}.png", _colour(v * 10 + k) if img is None else img)
    return tmp_path


def test_load_galleries_groups_sorted_and_ignores_extras(tmp_path):
    _folder(tmp_path, 3, 3)
    (tmp_path / "manifest.json").write_text("{}")
    (tmp_path / "car1" / ".DS_Store").write_bytes(b"x")
    _write(tmp_path / "car0" / "extra.jpg", _colour(99))
    g = gf.load_galleries(tmp_path)
    assert g.vehicle_ids == ["car0", "car1", "car2"] and g.spectrum == "visible"
    assert g.labels.tolist() == [0, 0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert g.images_per_vehicle == 3 and g.image_names()[3] == "car0/extra.jpg"


def test_nir_folder_accepts_grey_files_of_either_kind(tmp_path):
    grey = _colour()[:, :, 0]
    _write(tmp_path / "a" / "0.png", grey)
    _write(tmp_path / "a" / "1.png", cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))  # grey saved as RGB
    _write(tmp_path / "b" / "0.png", grey)
    _write(tmp_path / "b" / "1.jpg", grey)
    (tmp_path / "spectrum.txt").write_text("nir\n")
    g = gf.load_galleries(tmp_path)
    assert g.spectrum == "nir"
    for p in g.paths:
        img, data = gf.read_gallery_image(p, g.spectrum)
        assert img.shape == (48, 64, 1) and img.dtype == np.float32 and len(data) > 0


# --------------------------------------------------------------------------- exceptions


def test_missing_and_empty_folders(tmp_path):
    with pytest.raises(NotFoundError, match="not found"):
        gf.load_galleries(tmp_path / "nope")
    with pytest.raises(InputError, match="no vehicle folders"):
        gf.load_galleries(tmp_path)
    _write(tmp_path / "0.png", _colour())
    with pytest.raises(InputError, match="no vehicle folders; put each"):
        gf.load_galleries(tmp_path)


def test_vehicle_with_one_image(tmp_path):
    _folder(tmp_path, 2, 2)
    (tmp_path / "car1" / "1.png").unlink()
    with pytest.raises(InputError, match="car1 holds only one image"):
        gf.load_galleries(tmp_path)


def test_single_vehicle(tmp_path):
    _folder(tmp_path, 1, 3)
    with pytest.raises(InputError, match="at least two vehicles"):
        gf.load_galleries(tmp_path)


def test_non_image_file_and_loose_image(tmp_path):
    _folder(tmp_path)
    (tmp_path / "car0" / "notes.txt").write_text("hello")
    with pytest.raises(InputError, match="notes.txt is not a PNG or JPEG"):
        gf.load_galleries(tmp_path)
    (tmp_path / "car0" / "notes.txt").unlink()
    _write(tmp_path / "stray.png", _colour())
    with pytest.raises(InputError, match="stray.png lies beside"):
        gf.load_galleries(tmp_path)


def test_unreadable_image(tmp_path):
    _folder(tmp_path)
    (tmp_path / "car0" / "0.png").write_bytes(b"not a png")
    g = gf.load_galleries(tmp_path)
    with pytest.raises(InputError, match="not a readable"):
        gf.read_gallery_image(g.paths[0], g.spectrum)


def test_bad_spectrum_file(tmp_path):
    _folder(tmp_path)
    (tmp_path / "spectrum.txt").write_text("thermal")
    with pytest.raises(InputError, match="'visible' or 'nir'"):
        gf.load_galleries(tmp_path)


def test_mixed_spectra_rules(tmp_path):
    _folder(tmp_path)
    (tmp_path / "car1" / "spectrum.txt").write_text("nir")
    with pytest.raises(InputError, match="mixed spectra: .*car1.*says nir"):
        gf.load_galleries(tmp_path)
    (tmp_path / "car1" / "spectrum.txt").unlink()
    # nir set holding a colour image
    (tmp_path / "spectrum.txt").write_text("nir")
    g = gf.load_galleries(tmp_path)
    with pytest.raises(InputError, match="mixed spectra: .* colour image but the set is nir"):
        gf.read_gallery_image(g.paths[0], g.spectrum)
    # visible set holding a one-channel image
    (tmp_path / "spectrum.txt").write_text("visible")
    _write(tmp_path / "car0" / "0.png", _colour()[:, :, 0])
    with pytest.raises(InputError, match="mixed spectra: .*one-channel"):
        gf.read_gallery_image(gf.load_galleries(tmp_path).paths[0], "visible")


# --------------------------------------------------------------------------- known poses


def test_known_views_come_from_the_manifest(tiny_set):
    known = gf.load_known_views(gf.load_galleries(tiny_set))
    recs = {r["file"]: r for r in json.loads((tiny_set / "manifest.json").read_text())["images"]}
    assert sorted(known) == sorted(recs)
    name = sorted(known)[0]
    kw = known[name].fit_kwargs(160, 120)
    assert kw["model"] == recs[name]["template"] == "sedan" and kw["pose"] == recs[name]["pose"]
    assert (kw["intrinsics"].fx, kw["intrinsics"].width) == (recs[name]["intrinsics"]["fx"], 160)


def test_known_views_of_the_cycles_set(shared_data):
    g = gf.load_galleries(shared_data / "cycles-dev" / "galleries")
    known = gf.load_known_views(g)
    assert len(known) == 40 and known["g6_van_darkblue/g6_van_darkblue_0.png"].model == "suv"
    assert known["g5_truck_white/g5_truck_white_3.png"].intrinsics[0] > 0


def test_manifest_view_prefers_the_image_template_then_the_vehicle_then_its_category():
    pose = {"R": np.eye(3).tolist(), "t": [0, 0, 10]}
    ids = {"sedan", "suv"}
    assert gf.manifest_view({"pose": pose, "template": "suv"}, {"category": "sedan"}, ids, "x").model == "suv"
    assert gf.manifest_view({"pose": pose}, {"template": "suv", "category": "sedan"}, ids, "x").model == "suv"
    view = gf.manifest_view(
        {"pose": pose, "intrinsics": {"fx": 5, "fy": 6, "cx": 1, "cy": 2}}, {"category": "sedan"}, ids, "x"
    )
    assert (view.model, view.pose, view.intrinsics) == ("sedan", pose, (5.0, 6.0, 1.0, 2.0))
    with pytest.raises(InputError, match="q07.png names no known template"):
        gf.manifest_view({"pose": pose}, {"category": "van"}, ids, "q07.png")


def test_known_views_errors(tiny_set, tmp_path):
    g = tmp_path / "g"
    shutil.copytree(tiny_set, g)
    m = json.loads((g / "manifest.json").read_text())
    m["images"][0]["template"] = "hovercraft"
    (g / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match="no known template"):
        gf.load_known_views(gf.load_galleries(g))
    m["images"] = m["images"][1:]
    (g / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match="gives no pose for"):
        gf.load_known_views(gf.load_galleries(g))
    (g / "manifest.json").write_text("[]")
    with pytest.raises(InputError, match="no 'images' list"):
        gf.load_known_views(gf.load_galleries(g))
    (g / "manifest.json").unlink()
    with pytest.raises(InputError, match="known poses need"):
        gf.load_known_views(gf.load_galleries(g))


# --------------------------------------------------------------------------- boxes.json


def test_boxes_are_read_per_image(tmp_path):
    g = gf.load_galleries(_folder(tmp_path))
    assert gf.load_boxes(g) == {}
    (tmp_path / "boxes.json").write_text(json.dumps({"car0/0.png": [1, 2, 30, 20], "car1/1.png": [0, 0, 64, 48]}))
    g = gf.load_galleries(tmp_path)  # boxes.json beside the folders is not an image folder
    assert g.n_images == 4
    assert gf.load_boxes(g) == {"car0/0.png": (1.0, 2.0, 30.0, 20.0), "car1/1.png": (0.0, 0.0, 64.0, 48.0)}
    gf.check_box("car1/1.png", (0, 0, 64, 48), 64, 48)
    with pytest.raises(InputError, match="lies outside its 64x48 image"):
        gf.check_box("car1/1.png", (10, 0, 64, 48), 64, 48)


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not valid JSON"),
        ("[[1, 2, 3, 4]]", "must map image names"),
        ('{"car0/9.png": [1, 2, 3, 4]}', "not an image of the set"),
        ('{"car0/0.png": [1, 2, 3]}', "four numbers"),
        ('{"car0/0.png": [1, 2, 0, 4]}', "positive width and height"),
        ('{"car0/0.png": [1, 2, "nan", 4]}', "positive width and height"),
    ],
)
def test_bad_boxes_file(tmp_path, content, message):
    _folder(tmp_path)
    (tmp_path / "boxes.json").write_text(content)
    with pytest.raises(InputError, match=message):
        gf.load_boxes(gf.load_galleries(tmp_path))
