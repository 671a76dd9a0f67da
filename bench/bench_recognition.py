"""Recognition ranking speed: one fitted probe against 1,000 enrolled fits, side by side.

    .venv/bin/python -m bench.bench_recognition [--references 1000] [--repeat 5]

Enrolled fits: 10 synthetic vehicles (5 templates x 2 colours, fitted once with a known pose),
replicated to ``--references`` fits whose albedo maps (raw and regularised), raw texels and
uniform albedo are scaled by random colours (so every reference is distinct; storage-like copies via
``Fit.dumps``/``Fit.loads`` of the originals). The probe is fitted once. Printed medians, per
method: ``nmd_against_many`` cold (the probe's views of the 5 templates rendered inside the
call) and warm (views cached on the probe), against a ``match_fits`` loop over a sample of 40
references scaled to the full count. Target: 1,000 references ranked in <= 1 s after the
probe is fitted. Then the same with template views on every fit (engine.matching.template_views),
every template a close call so that every pair is compared under the 4 car templates as well as
its own (the dearest case), cold and warm, beside the own-template cold time of the same run.
About 6 GB of memory at 1,000 references.
"""

from __future__ import annotations

import copy
import dataclasses
import statistics
import time

import numpy as np

from bench.common import parser, run
from engine.core.camera import Intrinsics, look_at
from engine.core.sh import direction_from_angles, sh_from_light
from engine.matching.fit import Fit, fit_image
from engine.matching.match import METHODS, match_fits, nmd_against_many
from engine.matching.template_views import SHARED_TEMPLATES
from engine.sim.synth import render_image
from engine.templates.registry import CATEGORIES, get_template

K = Intrinsics.default(320, 240)


def _fit(model, albedo, az, light, seed):
    """A known-pose fit of one render, with template views: the same image fitted under each
    shared car template at that pose (what the views cost to rank does not depend on how their
    poses were found)."""
    pose = look_at(az, 15, 9.0)
    sh = np.repeat(sh_from_light(direction_from_angles(*light), 1.0, 0.2), 3, axis=0)
    s = render_image(get_template(model), pose, K, albedo, sh, background="clutter", noise_std=0.004, seed=seed)
    f = fit_image(s.image, "visible", model=model, pose=pose)
    f.template_views = {t: fit_image(s.image, "visible", model=t, pose=pose) for t in SHARED_TEMPLATES}
    # Every template a close call (template margin 0): every pair is compared under all four,
    # the dearest case (engine.matching.template_views).
    f.model_scores = dict.fromkeys(CATEGORIES, 1.0)
    return f


def _bare(f: Fit) -> Fit:
    """``f`` without its template views (compared under its own template)."""
    return dataclasses.replace(f, template_views={}, _cache=f._cache)


def _variant(base: Fit, rng) -> Fit:
    f = Fit.loads(base.dumps(), template=base.template)
    k = rng.uniform(0.5, 1.5, size=len(f.albedo))
    for v in f.template_views.values():
        _scale(v, k)
    return _scale(f, k)


def _scale(f: Fit, k) -> Fit:
    f.albedo = f.albedo * k
    f.mean_colour = f.mean_colour * k
    f.albedo_map = (f.albedo_map * k).astype(np.float32)
    f.match_albedo = (f.match_albedo * k).astype(np.float32)
    f.raw_texels = (f.raw_texels * k).astype(np.float32)
    return f


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--references", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    bases = [
        _fit(m, c, az, (20, 50), i)
        for i, (m, c, az) in enumerate(
            (m, c, az) for m in CATEGORIES for c, az in (((0.6, 0.15, 0.1), 30), ((0.2, 0.3, 0.6), 140))
        )
    ]
    shared_refs = [_variant(bases[i % len(bases)], rng) for i in range(a.references)]
    shared_probe = _fit("sedan", (0.6, 0.15, 0.1), 75, (150, 30), 99)
    refs, probe = [_bare(r) for r in shared_refs], _bare(shared_probe)
    print(
        f"{a.references} references over {len(CATEGORIES)} templates; probe crop "
        f"{probe.crop.shape[1]}x{probe.crop.shape[0]}"
    )
    print(f"{'method':>16} {'cold ms':>9} {'warm ms':>9} {'loop ms (scaled)':>17} {'loop/warm':>10}")
    for method in METHODS:
        cold, warm = [], []
        for _ in range(a.repeat):
            c, w = _cold_and_warm(probe, refs, method)
            cold.append(c)
            warm.append(w)
        sample = refs[:40]
        t0 = time.perf_counter()
        for r in sample:
            match_fits(r, probe, method)
        loop = 1e3 * (time.perf_counter() - t0) * len(refs) / len(sample)
        print(
            f"{method:>16} {statistics.median(cold):9.1f} {statistics.median(warm):9.1f} {loop:17.0f} "
            f"{loop / statistics.median(warm):10.1f}"
        )
    # Template views on both sides (the service's default for searched fits), every pair a
    # close call: compared under the 4 car templates and under the own one.
    print(
        f"\nwith template views ({len(SHARED_TEMPLATES)} car templates, every pair shared), beside the own "
        "template in the same run"
    )
    print(f"{'method':>16} {'cold ms':>9} {'warm ms':>9} {'own cold ms':>12} {'cold / own cold':>16}")
    for method in METHODS:
        cold, warm, own = [], [], []
        for _ in range(a.repeat):
            c, w = _cold_and_warm(shared_probe, shared_refs, method)
            cold.append(c)
            warm.append(w)
            own.append(_cold_and_warm(probe, refs, method)[0])
        print(
            f"{method:>16} {statistics.median(cold):9.1f} {statistics.median(warm):9.1f} "
            f"{statistics.median(own):12.1f} {statistics.median(cold) / statistics.median(own):16.2f}"
        )


def _cold_and_warm(probe: Fit, refs: list[Fit], method: str) -> tuple[float, float]:
    """ms of ``nmd_against_many`` with the probe's views of other templates and the references'
    texel maps dropped (cold), then again (warm)."""
    p = copy.copy(probe)
    p._cache = {"gbuf": probe._cache.get("gbuf")}  # keep its own view, drop the others
    p.template_views = {t: _fresh(v) for t, v in probe.template_views.items()}
    for r in refs:
        r._cache.pop("texels", None)
        for v in r.template_views.values():
            v._cache.pop("texels", None)
    t0 = time.perf_counter()
    nmd_against_many(p, refs, method)
    t1 = time.perf_counter()
    nmd_against_many(p, refs, method)
    return 1e3 * (t1 - t0), 1e3 * (time.perf_counter() - t1)


def _fresh(v: Fit) -> Fit:
    f = copy.copy(v)
    f._cache = {"gbuf": v._cache.get("gbuf")}
    return f


if __name__ == "__main__":
    run(main)
