"""The fit cache: keys by content, spectrum and engine version; fits, failures, matrices."""

from __future__ import annotations

import numpy as np

from engine.evaluation import fit_cache as fc


def test_keys_separate_bytes_spectrum_and_version(tmp_path):
    a, b = fc.FitCache(tmp_path, version="v1"), fc.FitCache(tmp_path, version="v2")
    assert a.key(b"abc", "visible") == a.key(b"abc", "visible")
    assert (
        len({a.key(b"abc", "visible"), a.key(b"abd", "visible"), a.key(b"abc", "nir"), b.key(b"abc", "visible")}) == 4
    )


def test_failures_and_matrices_round_trip(tmp_path):
    c = fc.FitCache(tmp_path, version="v1")
    k = c.key(b"img", "visible")
    assert c.get_fit(k) is None and c.get_error(k) is None
    c.put_error(k, "no vehicle found in the image")
    assert c.get_error(k) == "no vehicle found in the image"
    D = np.array([[np.nan, 0.5], [np.inf, np.nan]])
    mk = c.matrix_key("full", [k, "other"])
    assert mk != c.matrix_key("no_illumination", [k, "other"]) != c.matrix_key("full", ["other", k])
    c.put_matrix(mk, D)
    np.testing.assert_array_equal(c.get_matrix(mk), D)
    assert not list(tmp_path.rglob("*.tmp"))  # writes are atomic renames


def test_no_root_stores_nothing(tmp_path):
    c = fc.FitCache(None, version="v1")
    c.put_error("k", "x")
    c.put_matrix("m", np.zeros((2, 2)))
    assert c.get_error("k") is None and c.get_matrix("m") is None


def test_corrupt_entries_are_recomputed_not_fatal(tmp_path):
    c = fc.FitCache(tmp_path, version="v1")
    k = c.key(b"img", "visible")
    p = tmp_path / k[:2] / f"{k}.fit"
    p.parent.mkdir(parents=True)
    p.write_bytes(b"truncated")
    assert c.get_fit(k) is None
    (tmp_path / "nmd").mkdir()
    (tmp_path / "nmd" / "m.npy").write_bytes(b"junk")
    assert c.get_matrix("m") is None


def test_engine_version_tag_tracks_engine_sources(monkeypatch, tmp_path):
    from engine.templates import registry

    monkeypatch.setattr(registry, "_templates_dir", None)
    tag = fc.engine_version_tag()
    assert fc.engine_version_tag(str(tmp_path)) != tag  # user templates take part in the pose search
    registry.set_templates_dir(tmp_path)
    assert fc.engine_version_tag() == fc.engine_version_tag(str(tmp_path))
    registry.set_templates_dir(None)
    from engine import __version__

    assert tag.split("+")[0] == __version__ and len(tag.split("+")[1]) == 12 and tag == fc.engine_version_tag()
