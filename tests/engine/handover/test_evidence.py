"""engine.handover.evidence: every decision carries the evidence that decided it (issue 25), and
the re-rank of every row with the longer look-ahead on the simulated tunnel."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from engine.handover.batch import handover_folder
from engine.handover.densities import Gaussian1
from engine.handover.evidence import decision_evidence
from engine.handover.fused import PairModel, robust


def test_worked_number_of_the_docstring_and_the_runner_up():
    m = PairModel()
    m.timing = Gaussian1(0.0, 0.04, n0=1e6)  # mu 0, sigma 0.04
    R = np.array([[0.039, 0.2]])
    feas = np.ones((1, 2), bool)
    terms = {
        "model": m,
        "timing": np.array([[1.9, -2.0]]),
        "signature": np.array([[1.5, 0.1]]),
        "rerank": {"grey_map": np.array([[1.2, -0.5]]), "level": np.array([[0.0, 0.3]])},
    }
    cost = np.array([[-4.0, 1.0]])
    ev = decision_evidence(0, 0, ["a", "b"], terms, R, np.array([[1.7, 1.1]]), cost, np.array([0.5]), feas)
    assert ev["timing_z"] == pytest.approx(0.975) and ev["pair"] == "a"
    assert ev["rerank"] == {"grey_map": 1.2} and ev["rerank_nats"] == 1.2  # a zero term is left out
    assert ev["runner_up"] is None and ev["margin_nats"] == pytest.approx(4.5)  # "no match" at 0.5
    none = decision_evidence(0, -1, ["a", "b"], terms, R, np.array([[1.7, 1.1]]), cost, np.array([0.5]), feas)
    assert none["pair"] == "a" and none["runner_up"] == "a" and none["margin_nats"] == pytest.approx(-4.5)


def test_each_assignment_reports_the_terms_its_cost_is_made_of(shared_data):
    res = handover_folder(shared_data / "cycles-dev" / "tunnel")
    assert len(res["assignments"]) == 30
    for a in res["assignments"]:
        ev = a["evidence"]
        assert ev["pair"] == a["candidate"] and math.isfinite(ev["timing_z"])
        assert ev["signature_score"] == pytest.approx(a["score"], abs=1e-3)
        total = ev["timing_nats"] + float(robust(ev["signature_nats"] + ev["rerank_nats"]))
        assert -a["cost"] == pytest.approx(total, abs=0.01)
        assert set(ev["rerank"]) <= {"aspect", "level", "grey_map", "chroma_rg", "chroma_bg"}
    assert res["fused"]["unmatched_evidence"] == {}
    right = sum(a["template"] == a["candidate"] for a in res["assignments"])
    assert right >= 29  # measured 30


@pytest.mark.slow
def test_the_simulated_tunnel_gains_from_the_re_rank_of_every_row():
    """Seed 0 of the simulated tunnel (300 vehicles): 300 right with the re-rank of every row
    and the 8-sigma look-ahead, 296 with close calls only and 4 sigma (before issue 25)."""
    from engine.handover.assignment import load_handover_dir
    from engine.sim.tunnel import cached_tunnel

    root = cached_tunnel(Path(tempfile.gettempdir()) / "vmatch-test-cache", n_vehicles=300, seed=0)
    truth = load_handover_dir(root).truth
    res = handover_folder(root)
    right = sum(truth.get(a["template"]) == a["candidate"] for a in res["assignments"])
    assert right >= 298
    zs = [abs(a["evidence"]["timing_z"]) for a in res["assignments"]]
    assert np.median(zs) < 1.0  # the decided pairs sit inside the learned timing spread
