"""Fitting on every core (engine.evaluation.parallel): same fits, input order, progress lines."""

from __future__ import annotations

import io

import numpy as np

from engine.evaluation import recognition_eval as rec
from engine.evaluation.parallel import ProgressLog, progress_iter
from engine.matching.recipe import FitRecipe


def test_two_processes_give_the_same_fits_in_input_order(tiny_set):
    """A spawn pool of two fits the tiny set exactly as one process does (the NMD matrix
    bit for bit), each fit in its image's place."""
    g = rec.load_galleries(tiny_set)
    boxes = rec.load_boxes(g)
    recipe = FitRecipe(template_views=False)
    one = rec.fit_gallery(g, rec.FitCache(None), boxes=boxes, recipe=recipe, workers=1)
    two = rec.fit_gallery(g, rec.FitCache(None), boxes=boxes, recipe=recipe, workers=2)
    assert [f.model for f in one.fits] == [f.model for f in two.fits] and one.errors == two.errors
    for a, b in zip(one.fits, two.fits):
        np.testing.assert_array_equal(a.pose.R, b.pose.R)
        np.testing.assert_array_equal(a.albedo_map, b.albedo_map)
    D1 = rec.distance_matrix(g.n_images, rec.engine_distances(one.fits, "full"))
    D2 = rec.distance_matrix(g.n_images, rec.engine_distances(two.fits, "full"))
    np.testing.assert_array_equal(D1, D2)


def test_log_mode_writes_lines_with_the_time_left():
    out = io.StringIO()
    log = ProgressLog("fitting", 4, every_s=0.0, stream=out)
    for _ in range(4):
        log.update()
    lines = out.getvalue().splitlines()
    assert len(lines) == 4 and lines[-1].startswith("fitting: 4/4 (100 %)") and lines[0].endswith("left")
    assert list(progress_iter(range(3), None, "x", 3)) == [0, 1, 2]


def test_run_recognition_with_two_workers_reports_the_same_figures(tiny_set):
    """Fitting and comparing in the pool (compare_in_pool) gives the serial run's numbers."""
    kw = dict(methods=("full", "average_texture"), cache_dir=None, recipe=FitRecipe(template_views=False))
    one = rec.run_recognition(tiny_set, workers=1, **kw)
    two = rec.run_recognition(tiny_set, workers=2, **kw)
    assert one["methods"] == two["methods"] and one["failed_fits"] == two["failed_fits"]
