"""engine.evaluation.handover_eval: Table 1 on the simulated tunnel and on cycles-dev."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest

from engine.evaluation.handover_eval import METHODS, evaluate_handover
from engine.sim.tunnel import cached_tunnel

CACHE = Path(tempfile.gettempdir()) / "vmatch-test-cache"


@pytest.fixture(scope="module")
def tunnel300() -> Path:
    """300 simulated vehicles (rendered once, ~30-40 s, then reused from the temp cache)."""
    return cached_tunnel(CACHE, n_vehicles=300, seed=0)


@pytest.mark.slow
def test_simulated_tunnel_meets_the_papers_accuracy(tunnel300, tmp_path):
    res = evaluate_handover(tunnel300, tmp_path / "report")
    m = res["methods"]
    assert set(m) == set(METHODS)
    # The paper: 91 % with four signatures, 88 % with two. Measured here (seed 0): 95.0 % / 96.3 %
    # (seeds 1, 2: 95.7 / 92.7 and 93.0 / 93.0).
    assert m["signatures_4"]["accuracy"] >= 0.91
    assert m["signatures_2"]["accuracy"] >= 0.85
    # Signatures beat whole-image correlation and eigenimages, as in Table 1.
    assert m["signatures_4"]["accuracy"] > m["correlation_2d"]["accuracy"]
    assert m["signatures_4"]["accuracy"] > m["eigenimages"]["accuracy"]
    # And are far cheaper per pair than SIFT.
    assert m["signatures_4"]["ms_per_pair"] * 20 < m["sift"]["ms_per_pair"]
    assert res["dataset"]["true_pair_inside_gate"] == 300
    for name in ("results.json", "timing.json", "table.md", "table.html", "fig4_correlations.png"):
        assert (tmp_path / "report" / name).stat().st_size > 100
    assert json.loads((tmp_path / "report" / "results.json").read_text())["methods"] == m


@pytest.mark.slow
def test_cycles_dev_tunnel_every_method(shared_data, tmp_path):
    res = evaluate_handover(shared_data / "cycles-dev" / "tunnel", tmp_path)
    m = res["methods"]
    assert set(m) == set(METHODS)
    for v in m.values():
        assert 0.0 <= v["accuracy"] <= 1.0 and v["ms_per_pair"] > 0
    # Measured: signatures_4 0.633, signatures_2 0.667, sift 0.533, eigenimages 0.533,
    # correlation_2d 0.40 (toy proportions, glossy paint, sun/sky: harder than the simulation).
    assert m["signatures_4"]["accuracy"] >= 0.55
    assert m["signatures_4"]["accuracy"] >= m["correlation_2d"]["accuracy"]
    assert "signatures_4" in (tmp_path / "table.md").read_text()
