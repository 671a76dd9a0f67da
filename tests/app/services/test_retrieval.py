"""Recognition at scale through the API: the descriptor index is a cache of the database
(app.services.retrieval). Two app instances on one database stand for two processes."""

from __future__ import annotations

import pytest
from sqlalchemy import create_engine, text

from tests.app.conftest import known_pose_fields, render_shot

PAINTS = {"red": (0.7, 0.12, 0.1), "blue": (0.1, 0.25, 0.7), "silver": (0.6, 0.6, 0.62)}


@pytest.fixture(scope="module")
def shots():
    return {name: render_shot(azimuth=35.0 + 10 * i, albedo=a, seed=i) for i, (name, a) in enumerate(PAINTS.items())}


@pytest.fixture(scope="module")
def probe():
    return render_shot(azimuth=120.0, elevation=15.0, albedo=PAINTS["red"], light=(-0.4, -0.5, -0.75), seed=9)


def _enroll(client, name, s) -> str:
    g = client.post("/v1/galleries", json={"name": name}).json()
    r = client.post(f"/v1/galleries/{g['id']}/images", files=[s.part()], data=known_pose_fields(s))
    assert r.status_code == 201, r.text
    return g["id"]


def _recognize(client, s, **extra):
    r = client.post("/v1/recognize", files=[s.part("probe")], data={**known_pose_fields(s), "top_k": "5", **extra})
    assert r.status_code == 200, r.text
    return r.json()


# ----------------------------------------------------------------------------- smoke


@pytest.mark.slow
def test_two_stage_answers_like_the_exhaustive_ranking(client_factory, shots, probe):
    scale = client_factory(retrieval_min_images=1)
    exhaustive = client_factory(retrieval_min_images=1000)
    for name, s in shots.items():
        _enroll(scale, name, s)
    a, b = _recognize(scale, probe), _recognize(exhaustive, probe)
    assert a["retrieval"] == {"two_stage": True, "candidates": 3, "indexed": 3} and b["retrieval"] is None
    assert "search" in a["timings_ms"] and a["compared"] == 3
    assert [m["gallery_name"] for m in a["matches"]] == [m["gallery_name"] for m in b["matches"]]
    assert a["matches"][0]["gallery_name"] == "red" and a["matches"][0]["previews"]["relit"]
    for m, n in zip(a["matches"], b["matches"]):
        assert m["nmd"] == pytest.approx(n["nmd"], abs=0.02)


# ----------------------------------------------------------------------------- exception


@pytest.mark.slow
def test_no_illumination_and_an_empty_spectrum_take_the_exhaustive_path(client_factory, shots, probe):
    scale = client_factory(retrieval_min_images=1)
    _enroll(scale, "red", shots["red"])
    r = _recognize(scale, probe, method="no_illumination")
    assert r["retrieval"] is None and r["matches"][0]["gallery_name"] == "red"
    nir = scale.post("/v1/recognize", files=[probe.part("probe")], data={**known_pose_fields(probe), "spectrum": "nir"})
    assert nir.status_code == 404


# ----------------------------------------------------------------------------- feature


@pytest.mark.slow
def test_an_image_deleted_through_another_process_is_never_returned(client_factory, shots, probe):
    a = client_factory(retrieval_min_images=1)
    other = client_factory()
    ids = {name: _enroll(a, name, s) for name, s in shots.items()}
    assert _recognize(a, probe)["matches"][0]["gallery_name"] == "red"  # a's index now holds red
    assert other.delete(f"/v1/galleries/{ids['red']}").status_code == 204
    r = _recognize(a, probe)
    assert "red" not in [m["gallery_name"] for m in r["matches"]]
    assert r["retrieval"]["indexed"] == 2 and r["compared"] == 2


@pytest.mark.slow
def test_an_image_enrolled_through_another_process_is_found_next_time(client_factory, shots, probe):
    a = client_factory(retrieval_min_images=1)
    other = client_factory()
    _enroll(a, "blue", shots["blue"])
    assert [m["gallery_name"] for m in _recognize(a, probe)["matches"]] == ["blue"]
    _enroll(other, "red", shots["red"])
    r = _recognize(a, probe)
    assert r["retrieval"]["indexed"] == 2 and r["matches"][0]["gallery_name"] == "red"


@pytest.mark.slow
def test_a_process_takes_the_two_stage_path_once_others_enrolled_enough(client_factory, shots, probe):
    """The path check refreshes an index below the threshold (galleries grow elsewhere)."""
    a = client_factory(retrieval_min_images=2)
    other = client_factory()
    _enroll(a, "blue", shots["blue"])
    assert _recognize(a, probe)["retrieval"] is None  # one image: exhaustive
    _enroll(other, "red", shots["red"])
    r = _recognize(a, probe)
    assert r["retrieval"] == {"two_stage": True, "candidates": 2, "indexed": 2}


@pytest.mark.slow
def test_images_enrolled_before_the_descriptors_get_them_on_the_first_search(
    client_factory, database_url, shots, probe
):
    first = client_factory()
    for name, s in shots.items():
        _enroll(first, name, s)
    eng = create_engine(database_url)
    with eng.begin() as conn:  # as a database migrated from revision 0003 would be
        conn.execute(text("DELETE FROM fit_descriptors"))
    later = client_factory(retrieval_min_images=1)
    r = _recognize(later, probe)
    assert r["retrieval"]["indexed"] == 3 and r["matches"][0]["gallery_name"] == "red"
    with eng.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM fit_descriptors")).scalar() == 3
    eng.dispose()


@pytest.mark.slow
def test_without_full_fits_every_ranking_uses_the_compact_ones(client_factory, database_url, shots, probe):
    small = client_factory(store_full_fits=False)
    for name, s in shots.items():
        _enroll(small, name, s)
    eng = create_engine(database_url)
    with eng.connect() as conn:
        sizes = conn.execute(
            text(
                "SELECT length(i.fit_blob), length(d.compact) FROM images i JOIN fit_descriptors d ON d.image_id = i.id"
            )
        ).all()
    eng.dispose()
    assert len(sizes) == 3 and all(full == 0 and 0 < compact <= 16 * 1024 for full, compact in sizes)
    restarted = client_factory(store_full_fits=False)  # reads the fits from the database
    for c in (small, restarted):
        r = _recognize(c, probe)
        assert r["retrieval"] is None and r["compared"] == 3 and r["matches"][0]["gallery_name"] == "red"
    bad = restarted.post(
        "/v1/recognize", files=[probe.part("probe")], data={**known_pose_fields(probe), "method": "no_illumination"}
    )
    assert bad.status_code == 400 and "full fit" in bad.json()["detail"]


# ----------------------------------------------------------------------------- feature


@pytest.mark.slow
def test_candidates_carry_their_stored_evidence_only_when_the_re_rank_fuses_it(client_factory, shots, probe):
    import numpy as np

    from app.services.retrieval import retrieval_for

    c = client_factory(retrieval_min_images=1)
    for name, s in list(shots.items())[:2]:
        _enroll(c, name, s)
    r = retrieval_for(c.app.state.services)
    query = np.zeros(r.refresh("visible").dim, np.float32)
    fused, _ = r.candidates("visible", query, 5)
    bare, _ = r.candidates("visible", query, 5, with_evidence=False)
    assert len(fused) == len(bare) == 2
    assert all("evidence" in x.fit._cache for x in fused)  # read from images.evidence
    assert not any("evidence" in x.fit._cache for x in bare)  # an NMD-only re-rank skips the decoding
