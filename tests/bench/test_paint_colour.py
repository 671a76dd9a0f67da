"""bench.bench_paint_colour: the cases it reads and its ``--true-pose`` fits."""

from pathlib import Path

import numpy as np
import pytest

from bench.bench_paint_colour import SETS, cases, fitted
from bench.common import shared_data
from engine.matching.fit import Fit
from engine.templates.registry import list_templates

POSE_SET = shared_data() / SETS["pose"]
needs_data = pytest.mark.skipif(not (POSE_SET / "manifest.json").is_file(), reason="needs ../shared/data")


# cardinality


@needs_data
@pytest.mark.parametrize("name", sorted(SETS))
def test_every_case_names_a_template_and_a_pose(name):
    ids = {t.id for t in list_templates()}
    for c in cases(shared_data() / SETS[name]):
        assert c["true_view"].model in ids
        assert np.asarray(c["true_view"].pose["R"]).shape == (3, 3)
        assert np.asarray(c["true_view"].pose["t"]).shape == (3,)


# feature


@needs_data
def test_true_pose_fits_at_the_manifest_pose_and_caches_apart(tmp_path: Path):
    case = cases(POSE_SET)[:1]
    row = fitted(case, tmp_path, workers=1, true_pose=True)[0]
    assert row["model"] == case[0]["true_view"].model
    (blob,) = tmp_path.iterdir()
    assert blob.name == f"pose_{Path(case[0]['file']).stem}_true.npz"
    fit = Fit.loads(blob.read_bytes())
    assert np.allclose(fit.pose.R, case[0]["true_view"].pose["R"], atol=1e-6)
    assert len(row["paint"]) == 3 and all(np.isfinite(row["paint"]))
