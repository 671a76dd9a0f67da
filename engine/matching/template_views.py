"""Template views: one image fitted under every car template, so two images compare shape for shape.

Why: a comparison relights the reference's template into the target's pose. Two images of one
real car are often fitted with different templates (our five shapes are approximate, and the
class is decided by a few per cent of edge distance), and then the texel maps of two different
shapes are compared. Fitting each image once per car template (``SHARED_TEMPLATES``, the pose
searched for that template alone, in its own box inside the box the image's own search ran in)
and averaging the NMD over the templates leaves the shape uncertain and averages it out.

Rule (engine.matching.match.nmd_against_many and match_fits). The template *margin* of a fit
is ln(second-lowest / lowest model score) of its own search: how clearly one template won.
On our own renders our templates are the true shapes and the margin is large (median 0.36-0.39
on the synthetic sets), and the shape difference between two chosen templates is evidence
that the vehicles differ; on cars that are not ours it is small (median 0.06-0.07 on
apollo-dev and cycles-dev) and the chosen template is a guess. So each fit gets a shared weight
``w = clip((DECIDED_AT - margin) / (DECIDED_AT - AMBIGUOUS_AT), 0, 1)`` (0 without views), a
pair ``lam = (w_ref + w_tgt) / 2``, and the distance is
``lam * shared + (1 - lam) * own``: ``shared`` the mean of the finite per-template NMDs over the
four car templates (inf when none is finite), ``own`` the NMD under the reference's own template
(the paper's). Worked number: margins 0.05 and 0.125 give w = 1 and 0.5, lam = 0.75; per-template
NMDs (compact 0.10, sedan 0.12, suv inf, pickup 0.14) give shared 0.12, and with own 0.20 the
distance is 0.75 x 0.12 + 0.25 x 0.20 = 0.14. A fit made with the caller's model or pose has no
views (w = 0): its pairs compare under the own template as before.

Measured (rank-1 at gallery size 1, full method; own template -> this rule; ``vmatch evaluate
recognition`` with and without ``--no-template-views``, and bench_template_sharing ``--quick`` for
the located rows): synthetic visible 94.8 -> 95.1 %, synthetic nir 77.2 -> 78.7 %, cycles-dev
with boxes 59.2 -> 71.3 %, apollo-dev with boxes 51.8 -> 65.4 %, apollo-dev located 51.4 ->
60.2 %, cycles-dev located 51.7 -> 53.3 %. Averaging over the car templates alone (lam = 1) gave
the real sets about the same in a scratch run but the synthetic ones 70.9 / 27.8 %: there the
template is right and other templates' fits are poor.

The truck is left out: it is a different vehicle class, not a shape variant of a car, and
averaging it in would compare every car through a box van.
"""

from __future__ import annotations

import math
import time

import numpy as np

from engine.core.blas import single_thread_blas
from engine.core.errors import VmatchError

from .fit import Fit, fit_image
from .fit_inputs import check_image

SHARED_TEMPLATES = ("compact", "sedan", "suv", "pickup")
# Template margins (module docstring) at or below which a fit's template is a guess (shared
# weight 1), at or above which it is decided (0); linear between.
AMBIGUOUS_AT = 0.10
DECIDED_AT = 0.15


def fit_template_views(image: np.ndarray, fit: Fit, templates=SHARED_TEMPLATES) -> dict[str, Fit]:
    """The image fitted once per template of ``templates``, with ``fit``'s camera: the template's
    own box inside ``fit.search_box`` (``engine.pose.no_box.template_box``: where its best quick
    placement there lands), then the pose searched for that template alone in that box.

    Why not ``fit.search_box`` as it is: it was cut to the winning template's outline, and the
    box search wants the outline to fill its box, which squeezes the others. Measured on the
    development galleries (full, rank-1 at gallery size 1, located; own choice 51.4 / 51.7 %):
    in the search box 58.8 / 55.6 %, in each template's own box 62.0 / 55.8 %, each template
    located afresh without a box 62.8 / 60.8 % but at 4x the cost (bench_template_sharing).
    ``image`` is the array ``fit`` was made from. Returns {template id: Fit}; views carry no views.
    """
    from engine.pose.no_box import template_box
    from engine.templates.registry import get_template

    img = check_image(image, fit.spectrum)
    box = fit.search_box if fit.search_box is not None else fit.bbox
    views: dict[str, Fit] = {}
    for t in templates:
        try:
            own_box = template_box(img, fit.intrinsics, box, get_template(t))
            # At the template's own height whatever the image's own fit did (adapted shape): a
            # view is compared triangle for triangle with other images' views of its template,
            # and one height keeps each triangle on the same part of every vehicle. (Stretched
            # views, scratch run with boxes: apollo-dev 68.1 -> 65.2 %, cycles-dev 64.5 -> 66.1 %.)
            views[t] = fit_image(
                img,
                fit.spectrum,
                bbox=own_box,
                intrinsics=fit.intrinsics,
                model=t,
                adapted_shape=False,
                view=fit.view_prior,
            )
        except VmatchError:  # this template finds nothing there: the image compares under its own
            continue
    return views


def with_template_views(image: np.ndarray, fit: Fit, templates=SHARED_TEMPLATES) -> Fit:
    """``fit`` with ``template_views`` filled (in place, and returned); its ``timings_ms`` gains
    ``views`` (ms) and its total includes them. Only a fit whose template the search chose
    among several gets views: with the caller's model (or model and pose) the template is
    the caller's statement, not a guess."""
    if len(fit.model_scores) < 2:
        return fit
    t0 = time.perf_counter()
    with single_thread_blas():  # as fit_image: thousands of small products
        fit.template_views = fit_template_views(image, fit, templates)
    ms = 1e3 * (time.perf_counter() - t0)
    fit.timings_ms["views"] = ms
    fit.timings_ms["total"] = float(fit.timings_ms.get("total", 0.0)) + ms
    return fit


def shares_templates(a, b) -> bool:
    """Both fits carry a view for every shared template (else they compare under their own)."""
    va, vb = getattr(a, "template_views", None) or {}, getattr(b, "template_views", None) or {}
    return all(t in va and t in vb for t in SHARED_TEMPLATES)


def template_margin(fit) -> float:
    """ln(second-lowest / lowest) of ``fit.model_scores`` over its finite, positive scores (a
    score is a distance, so never 0 in practice); inf with fewer than two of them.

    >>> round(template_margin(type("F", (), {"model_scores": {"sedan": 2.0, "suv": 2.2, "truck": 3.0}})()), 4)
    0.0953
    """
    v = sorted(
        float(x)
        for x in (getattr(fit, "model_scores", None) or {}).values()
        if x is not None and math.isfinite(float(x)) and float(x) > 0
    )
    return math.log(v[1] / v[0]) if len(v) >= 2 else math.inf


def shared_weight(fit) -> float:
    """How much this fit's comparisons lean on the shared templates, in [0, 1] (module docstring);
    0 for a fit without template views."""
    if not getattr(fit, "template_views", None):
        return 0.0
    m = template_margin(fit)
    return float(min(1.0, max(0.0, (DECIDED_AT - m) / (DECIDED_AT - AMBIGUOUS_AT))))


def pair_weight(a, b) -> float:
    """``lam`` of a pair: the mean of the two shared weights, 0 unless both have every view."""
    return 0.5 * (shared_weight(a) + shared_weight(b)) if shares_templates(a, b) else 0.0


def blend(own, shared, lam) -> np.ndarray:
    """``lam * shared + (1 - lam) * own`` where both are finite; where only one is, that one
    (a pair one way cannot compare may still be compared the other); inf where neither is."""
    own, shared, lam = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (own, shared, lam)))
    fo, fs = np.isfinite(own), np.isfinite(shared)
    with np.errstate(invalid="ignore"):
        mixed = lam * shared + (1 - lam) * own
    return np.where(fo & fs, mixed, np.where(fs, shared, np.where(fo, own, np.inf)))


def mean_finite(per_template: np.ndarray) -> np.ndarray:
    """Mean over axis 0 of the finite values, inf where none is (the shared distance).

    >>> mean_finite(np.array([[0.10], [0.12], [np.inf], [0.14]]))
    array([0.12])
    """
    d = np.asarray(per_template, dtype=np.float64)
    ok = np.isfinite(d)
    n = ok.sum(axis=0)
    s = np.where(ok, d, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / np.maximum(n, 1), np.inf)
