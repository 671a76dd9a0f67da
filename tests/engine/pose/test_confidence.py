"""engine.pose.confidence: the calibrated trust in a fitted pose."""

from __future__ import annotations

import math

import pytest

from engine.pose import confidence as cf

# ----------------------------------------------------------------------------- smoke


def test_in_unit_interval():
    for cost in (0.5, 1.0, 2.0, 4.0, 10.0):
        for rival in (cost, 1.2 * cost, 3 * cost, math.inf):
            assert 0.0 <= cf.fit_confidence(cost, rival) <= 1.0


# ----------------------------------------------------------------------------- exception


def test_nothing_fitted_is_no_confidence():
    assert cf.fit_confidence(math.inf, math.inf) == 0.0
    assert cf.fit_confidence(0.0, 1.0) == 0.0


# ----------------------------------------------------------------------------- feature


def test_worse_fits_and_closer_rivals_are_trusted_less():
    # The calibration's signs: a higher edge/shading cost and a rival nearer in cost lower it.
    assert cf.B < 0 < cf.C
    assert cf.fit_confidence(1.5, 3.0) > cf.fit_confidence(4.0, 8.0)
    assert cf.fit_confidence(2.0, 4.0) > cf.fit_confidence(2.0, 2.1)
    # No rival judged counts as the largest margin.
    assert cf.fit_confidence(2.0, math.inf) == pytest.approx(cf.fit_confidence(2.0, 2.0 * cf.MAX_MARGIN))


def test_worked_number_of_the_docstring():
    z = cf.A + cf.B * math.log(2.0) + cf.C * math.log(1.3)
    assert cf.fit_confidence(2.0, 2.6) == pytest.approx(1 / (1 + math.exp(-z)))
    assert cf.fit_confidence(2.0, 2.6) == pytest.approx(0.983, abs=1e-3)
    assert cf.fit_confidence(2.0, 2.1) == pytest.approx(0.903, abs=1e-3)
    assert cf.fit_confidence(3.0, 3.15) == pytest.approx(0.608, abs=1e-3)
