"""engine.pose.no_box: the whole-vehicle rule (a part of a vehicle is no vehicle) and the
candidate list it orders. The search itself is covered on real data by bench_real_fit's
``nobox`` mode and by tests/engine/pose/test_locate.py."""

from types import SimpleNamespace

import pytest

from engine.pose.no_box import PART_AREA, PART_COST, _candidates, _inside_fraction, _whole_vehicle


def _est(box):
    return SimpleNamespace(bbox=list(box))


class TestSmoke:
    def test_inside_fraction_worked_numbers(self):
        assert _inside_fraction([10, 10, 10, 10], [0, 0, 100, 100]) == 1.0
        assert _inside_fraction([0, 0, 10, 10], [5, 0, 100, 100]) == pytest.approx(0.5)
        assert _inside_fraction([0, 0, 10, 10], [50, 50, 10, 10]) == 0.0


class TestFeature:
    def test_a_part_gives_way_to_its_vehicle(self):
        """apollo-dev q11: a bumper outline (175 x 54) at 3.19 inside the car's fit at 3.22."""
        part, car = _est([271, 321, 175, 54]), _est([176, 88, 334, 343])
        results = [(part, 3.19, None, 0), (car, 3.22, None, 1)]
        assert _whole_vehicle(results[0], results)[0] is car

    def test_a_much_worse_fit_does_not_take_over(self):
        part, car = _est([271, 321, 175, 54]), _est([176, 88, 334, 343])
        results = [(part, 3.0, None, 0), (car, 3.0 * PART_COST * 1.05, None, 1)]
        assert _whole_vehicle(results[0], results) is None

    def test_a_neighbour_is_not_a_whole(self):
        """Two vehicles side by side, or one barely larger: the better fit stays."""
        a = _est([0, 0, 100, 60])
        beside = _est([120, 0, 150, 90])
        similar = _est([-5, -5, 110, 70])  # contains a, but less than PART_AREA times its area
        assert 110 * 70 < PART_AREA * 100 * 60
        results = [(a, 2.0, None, 0), (beside, 2.05, None, 1), (similar, 2.05, None, 2)]
        assert _whole_vehicle(results[0], results) is None

    def test_candidates_put_the_winner_first(self):
        found = {0: {"bbox": [271, 321, 175, 54], "cost": 3.19}, 1: {"bbox": [176, 88, 334, 343], "cost": 3.22}}
        out = _candidates([found[0]["bbox"], found[1]["bbox"]], [None, None], found, win=1)
        assert [e["cost"] for e in out] == [3.22, 3.19]
