"""Reflectance cost per frame (uniform albedo, SH lighting, per-texel albedo map), side by side.

    .venv/bin/python -m bench.bench_reflectance [--repeat 7]

For synthetic frames of 320x240 and 640x480 (sedan and SUV, clutter, noise, a highlight)
it prints medians in ms of: the work view (crop + G-buffer render; above FIT_MAX_SIDE also
the area-averaged basis), uniform albedo (Eqs. 1.3-1.5), SH lighting (Eq. 1.6), the albedo
map + raw texels, its regularised version for matching (``reg``:
engine.photometry.albedo_map.regularised_albedo), and the whole ``fit_image`` with a known model and pose
(which also renders
the match crop and scores Eq. 1.1 of the pose), plus the albedo error of each frame.
"""

from __future__ import annotations

import numpy as np

from bench.common import parser, run, timed
from engine.core.camera import Intrinsics, look_at
from engine.core.sh import direction_from_angles, sh_from_light
from engine.matching.fit import fit_image
from engine.matching.work_view import projected_box, work_view
from engine.photometry.albedo_map import estimate_albedo_map, raw_texel_colours, regularised_albedo
from engine.photometry.lighting import estimate_lighting
from engine.photometry.reflectance import estimate_albedo_from_render
from engine.render.renderer import get_renderer
from engine.sim.synth import render_image
from engine.templates.registry import get_template


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    print(f"renderer: {get_renderer().gl_renderer}")
    print(
        f"{'frame':>9} {'model':>6} {'view':>7} {'albedo':>7} {'light':>6} {'map':>6} {'reg':>6} {'a+l+map+reg':>11} "
        f"{'fit_image':>9} {'albedo err %':>12}"
    )
    albedo = np.array([0.55, 0.25, 0.15])
    sh = np.repeat(sh_from_light(direction_from_angles(30, 40), 1.0, 0.2), 3, axis=0)
    for W, H in ((320, 240), (640, 480)):
        for model in ("sedan", "suv"):
            tpl = get_template(model)
            K = Intrinsics.default(W, H)
            pose = look_at(35, 15, 9.0)
            s = render_image(tpl, pose, K, albedo, sh, background="clutter", noise_std=0.004, highlight=0.4)
            box = projected_box(tpl, pose, K)
            wv, t_view = timed(lambda: work_view(s.image, K, tpl, pose, box), a.repeat)
            (est, vals, B, _), t_alb = timed(
                lambda: estimate_albedo_from_render(wv.image, wv.gbuf, wv.basis, wv.pure), a.repeat
            )
            l, t_light = timed(lambda: estimate_lighting(vals, B, est.albedo, est.inliers), a.repeat)
            F = tpl.render.n_triangles
            valid = ~wv.gbuf.edges if wv.pure is None else (~wv.gbuf.edges & wv.pure)
            (tm, _), t_map = timed(
                lambda: (
                    estimate_albedo_map(wv.image, wv.gbuf, l, F, basis=wv.basis, valid=valid),
                    raw_texel_colours(wv.image, wv.gbuf, F),
                ),
                a.repeat,
            )
            _, t_reg = timed(lambda: regularised_albedo(tm, tpl.render, est.albedo), a.repeat)
            fit, t_fit = timed(lambda: fit_image(s.image, "visible", model=model, pose=pose), a.repeat)
            err = 100 * np.abs(fit.albedo / albedo - 1).max()
            print(
                f"{W}x{H:<5} {model:>6} {t_view:7.1f} {t_alb:7.1f} {t_light:6.2f} {t_map:6.1f} "
                f"{t_reg:6.1f} {t_alb + t_light + t_map + t_reg:11.1f} {t_fit:9.1f} {err:12.2f}"
            )


if __name__ == "__main__":
    run(main)
