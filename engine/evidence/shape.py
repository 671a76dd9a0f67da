"""Shape evidence that belongs to the vehicle: scale-free proportions read from a stored fit.

``shape_of(fit)`` stretches each car template the fit holds a view of (``fit.template_views``:
the image fitted under compact, sedan, suv and pickup, each with its own pose; without views,
the fit's own template) part by part onto the crop's edges with that view's pose held
(engine.evidence.shape_fit), reads the stretched lengths, and pools the templates: each view's
proportions weighted by their precision (the inverse variance the fit's normal matrix gives)
and by how well the stretched template explains the edges (``exp(-(cost - best) / COST_SCALE)``,
crop px). So the proportions are the vehicle's, not the template that won the pose search.

Parameters (``PARAMETERS``; all natural logs of ratios of lengths, so free of the unknown
distance and scale of one pinhole image):

* ``length_height`` ln(L / H), ``width_height`` ln(W / H): the box of the vehicle;
* ``greenhouse`` ln(greenhouse height / body height): the glass above the beltline against
  the body below it (an SUV's tall body, a coupe's low roof);
* ``cabin`` ln(cabin length / (L - cabin length)): windscreen base to rear-window base
  against the two ends;
* ``ends`` ln(longer end / shorter end): bonnet against boot, sorted so that a fit turned
  round (front seen as rear) reads the same; a sedan's boot makes it small, a hatchback's or
  an SUV's missing boot large.

Each parameter has a reliability ``1 / variance`` (ln units): a side view cannot see the width
(at azimuth 90 the width is foreshortened to nothing) and a front view cannot see the length,
and their variances say so. Worked number: a side view's ``length_height`` sd 0.03 (3 %) has
reliability 1111, a front view's sd 0.3 (30 %) reliability 11.

The category (``compact``, ``sedan``, ``suv``, ``pickup``: the car templates the views hold;
the truck has no view) is the template class whose own
proportions (the unstretched templates read by ``Landmarks.measure``) lie nearest to the
vehicle's, in a distance that weights each parameter by its reliability; its ``scores`` are
the softmax of minus half that squared distance, with the runner-up.

``shape_distance(a, b)``: sqrt of the mean over parameters of the squared difference over its
combined variance (``var_a + var_b + FLOOR_SD**2``); NaN when no parameter is finite in both.

Measured (``python -m bench.bench_shape --sets apollo,traffic,cycles --workers 1``, the sets'
boxes, default recipe; not quiet, 2 shared cores). ln(L/H) within / between vehicles (pooled
sd about each vehicle's mean / sd of the vehicles' means): apollo-dev galleries 0.087 / 0.045
(ratio 1.95; over the 24 of 50 images that read it to sd <= 0.08, 0.031 / 0.066 = 0.47),
apollo-dev/traffic 0.066 / 0.060 (1.10; 59 of 150: 0.73), cycles-dev 0.080 / 0.098 (0.81; 10
of 40: 0.75); ln(W/H) 1.49, 2.03, 1.76; greenhouse, cabin and ends are read to sd <= 0.08 by
almost no image (the prior holds them). #26 asks for <= 1/3: not met. Category agreement of
two images of one vehicle 34 / 29 / 40 % (the template that won today 33 / 46 / 28 %); AUC of
``shape_distance`` same against different 0.54 / 0.54 / 0.65 (pairs of one true colour 0.59 /
0.55 / 0.74). Why: a view's ln(L/H) error follows its pose's elevation error (apollo-dev, the
views read to 8 %: correlation 0.71, 0.005 per degree; the views' elevation errors are 5-7 deg
rms and the rotation freedom of the stretch fit moves them by < 0.5 deg), and the car's cast
shadow joins its lower edge. ``shape_of`` costs 166-196 ms wall per fit (median), 164-171 ms
CPU over all threads.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from engine.core.errors import InputError

from .shape_fit import StretchFit, fit_stretch, landmarks

PARAMETERS = ("length_height", "width_height", "greenhouse", "cabin", "ends")
CATEGORY_TEMPLATES = ("compact", "sedan", "suv", "pickup")
COST_SCALE = 0.25  # crop px: a view whose stretched chamfer is 0.25 px worse weighs 1/e as much
FLOOR_SD = 0.02  # ln units: no two images agree better than 2 % on a ratio
MAX_SD = 0.5  # a parameter whose sd exceeds this (ln units: a factor 1.65) is read as unseen
SEEN_SD = 0.08  # sd (ln units) at or below which a parameter counts as read well (bench_shape's "reliable")
GEOMETRIC_SD = 0.02  # ln units: a length seen face-on is read to 2 %, one foreshortened by c to 2 % / c


@dataclass
class ShapeDescriptor:
    """Scale-free shape of one vehicle image (module docstring): ``values`` and ``variances``
    per parameter of ``PARAMETERS`` (ln units; NaN value / inf variance where unseen), the
    category with its runner-up and softmax ``scores``, the per-template ``views`` it pooled
    ({template id: {"weight", "cost_px", "values"}}) and the milliseconds it took."""

    values: dict[str, float]
    variances: dict[str, float]
    category: str
    runner_up: str
    scores: dict[str, float]
    views: dict = field(default_factory=dict)
    ms: float = 0.0

    def reliability(self, name: str) -> float:
        """1 / variance of parameter ``name`` (0 where unseen)."""
        v = self.variances.get(name, math.inf)
        return 0.0 if not math.isfinite(v) or v <= 0 else 1.0 / v

    def ratios(self) -> dict[str, float]:
        """The parameters as plain ratios (exp of the values), e.g. ``length_height`` 2.9."""
        return {k: float(math.exp(v)) if math.isfinite(v) else math.nan for k, v in self.values.items()}

    def to_json(self) -> dict:
        """JSON-able: ratios, sds (ln units), category, runner-up and scores."""
        sd = {k: (math.sqrt(v) if math.isfinite(v) else None) for k, v in self.variances.items()}
        return {
            "ratios": {k: (None if math.isnan(v) else round(v, 4)) for k, v in self.ratios().items()},
            "sd_ln": {k: (None if v is None else round(v, 4)) for k, v in sd.items()},
            "category": self.category,
            "runner_up": self.runner_up,
            "scores": {k: round(v, 4) for k, v in self.scores.items()},
        }


def _log_params(m: dict[str, float]) -> np.ndarray:
    """The parameters (ln ratios) of stretched lengths ``m`` (``Landmarks.measure``)."""
    ends = sorted((m["front"], m["rear"]))
    return np.array(
        [
            math.log(m["length"] / m["height"]),
            math.log(m["width"] / m["height"]),
            math.log(m["greenhouse"] / m["body"]),
            math.log(m["cabin"] / (m["front"] + m["rear"])),
            math.log(max(ends[1], 1e-6) / max(ends[0], 1e-6)),
        ]
    )


def _geometric_var(az_deg: float, el_deg: float) -> np.ndarray:
    """Variance floor (ln units) of each parameter from how the view foreshortens it: the
    length is seen through |sin az|, the width through |cos az| (and sin el from above), the
    heights through cos el; a parameter is as uncertain as its least-seen length.
    Worked number: azimuth 80, elevation 15: length 0.985, width max(0.174, 0.259) = 0.259,
    so width_height sd GEOMETRIC_SD / 0.259 = 0.116."""
    a, e = math.radians(az_deg), math.radians(el_deg)
    seen_l = max(abs(math.sin(a)), 1e-3)
    seen_w = max(abs(math.cos(a)), abs(math.sin(e)), 1e-3)
    seen_h = max(math.cos(e), 1e-3)
    sd = GEOMETRIC_SD / np.array([min(seen_l, seen_h), min(seen_w, seen_h), seen_h, seen_l, seen_l * seen_l])
    return sd**2


def _param_cov(sf: StretchFit) -> tuple[np.ndarray, np.ndarray]:
    """The view's parameters and their variances: the delta method through the fit's
    covariance (numerical gradient) plus the view's geometric floor (``_geometric_var``)."""
    th = sf.theta[:6]
    p0 = _log_params(sf.landmarks.measure(np.exp(th)))
    G = np.zeros((len(p0), 6))
    h = 1e-4
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        G[:, k] = (_log_params(sf.landmarks.measure(np.exp(th + d))) - p0) / h
    var = np.einsum("ik,kl,il->i", G, sf.cov, G)
    return p0, np.maximum(var, 0.0) + _geometric_var(sf.azimuth_deg, sf.elevation_deg)


def _reference(tid: str) -> np.ndarray:
    from engine.templates.registry import get_template

    return _log_params(landmarks(get_template(tid)).measure(np.ones(6)))


def _pool(rows: list[tuple[str, StretchFit]]) -> tuple[np.ndarray, np.ndarray, dict]:
    costs = np.array([sf.cost_after for _, sf in rows])
    w_fit = np.exp(-(costs - costs.min()) / COST_SCALE)
    vals, vars_ = zip(*(_param_cov(sf) for _, sf in rows))
    V, S = np.array(vals), np.array(vars_) + FLOOR_SD**2
    wv = w_fit[:, None] / S
    mean = (wv * V).sum(0) / wv.sum(0)
    # Precision of the pool, widened by how much the templates disagree where they fit alike.
    spread = (w_fit[:, None] * (V - mean) ** 2).sum(0) / w_fit.sum()
    var = 1.0 / wv.sum(0) * w_fit.sum() + spread
    views = {
        t: {"weight": float(w), "cost_px": float(sf.cost_after), "values": dict(zip(PARAMETERS, map(float, v)))}
        for (t, sf), w, v in zip(rows, w_fit, V)
    }
    return mean, var, views


def _category(values: np.ndarray, variances: np.ndarray) -> tuple[str, str, dict[str, float]]:
    ok = np.isfinite(values) & np.isfinite(variances)
    d2 = {}
    for t in CATEGORY_TEMPLATES:
        ref = _reference(t)
        d2[t] = float(np.sum(((values - ref) ** 2 / variances)[ok])) if ok.any() else 0.0
    lo = min(d2.values())
    z = {t: math.exp(-0.5 * (d - lo)) for t, d in d2.items()}
    tot = sum(z.values())
    scores = {t: v / tot for t, v in z.items()}
    order = sorted(scores, key=scores.get, reverse=True)
    return order[0], order[1], scores


def shape_of(fit) -> ShapeDescriptor:
    """The fit's shape descriptor (module docstring), memoised in ``fit._cache["shape"]``.
    Raises InputError for an object that is not a fit with a crop and pose, or when no
    template of it shows edges in its crop."""
    cache = getattr(fit, "_cache", None)
    if cache is None or not hasattr(fit, "crop") or not hasattr(fit, "pose"):
        raise InputError("shape_of needs a vmatch Fit (with crop, crop_intrinsics, pose and template)")
    hit = cache.get("shape")
    if hit is not None:
        return hit
    t0 = time.perf_counter()
    views = {t: v for t, v in (fit.template_views or {}).items() if t in CATEGORY_TEMPLATES}
    sources = list(views.items()) or [(fit.template.id, fit)]
    rows = []
    for tid, v in sources:
        try:
            rows.append((tid, fit_stretch(v.crop, v.crop_intrinsics, v.template, v.pose)))
        except ValueError:
            continue
    if not rows:
        raise InputError("no template of this fit shows edges in its crop: no shape to read")
    mean, var, pooled = _pool(rows)
    var = np.where(var > MAX_SD**2, np.inf, var)
    mean = np.where(np.isfinite(var), mean, np.nan)
    cat, runner, scores = _category(mean, var)
    out = ShapeDescriptor(
        values=dict(zip(PARAMETERS, map(float, mean))),
        variances=dict(zip(PARAMETERS, map(float, var))),
        category=cat,
        runner_up=runner,
        scores=scores,
        views=pooled,
        ms=1e3 * (time.perf_counter() - t0),
    )
    cache["shape"] = out
    return out


def shape_distance(a: ShapeDescriptor, b: ShapeDescriptor) -> float:
    """Root mean over the parameters seen in both of (difference)^2 / (var_a + var_b +
    FLOOR_SD^2), ln units: ~1 for two images of one vehicle whose variances are right, larger
    for two different ones; NaN when no parameter is seen in both. Worked number: one
    parameter each, values 1.00 and 1.10 with variances 0.0021 and 0.0021 (sd ~0.046):
    0.1 / sqrt(0.0046) = 1.47."""
    num, n = 0.0, 0
    for k in PARAMETERS:
        va, vb = a.values.get(k, math.nan), b.values.get(k, math.nan)
        sa, sb = a.variances.get(k, math.inf), b.variances.get(k, math.inf)
        if not all(math.isfinite(x) for x in (va, vb, sa, sb)):
            continue
        num += (va - vb) ** 2 / (sa + sb + FLOOR_SD**2)
        n += 1
    return math.sqrt(num / n) if n else math.nan
