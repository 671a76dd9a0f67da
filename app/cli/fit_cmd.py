"""``vmatch fit IMAGE`` and ``vmatch match REFERENCE TARGET``: the fit pipeline on files.

``fit`` prints the contract's fit result; ``--model ID --pose JSON`` skips model choice and
pose search (``--model`` alone searches the pose of that template only). ``--out DIR`` writes
overlay.png, rerendered.png and albedo.png. ``match`` fits both images (options per side:
``--reference-*`` / ``--target-*``; ``--intrinsics`` applies to both unless a side sets its
own) and prints ``{"nmd", "decision", "p_same", "method", "compare", "common_pixels", "residuals",
"calibration", "reference": fit, "target": fit}``; ``nmd`` is null when the two views share too few
pixels to compare (then ``p_same`` is the prior and the decision "unsure"). ``decision`` and
``p_same`` come from the packaged calibration of the spectrum, or ``--calibration FILE``
(engine.decision.calibration); ``residuals`` says per part where the two differ
(engine.decision.residuals). ``--out DIR`` writes relit.png, target_rerendered.png and
residual.png (the heat map of the residual on the relit reference).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from types import SimpleNamespace

from engine.core.imageio import read_image, write_png
from engine.pose.view_prior import VIEWS

SPECTRA = ("visible", "nir")
ADAPT_HELP = (
    "also try the leading templates stretched 1.2x and 1.4x in height; the fit's shape says "
    "which height won (engine.templates.shape; VMATCH_ADAPTED_SHAPE in the service)"
)
VIEWS_HELP = (
    "also fit each searched image under every car template and compare pairs under each, averaged "
    "(engine.matching.template_views; VMATCH_TEMPLATE_VIEWS in the service; default on). "
    "--no-template-views compares under the reference's own template only (the paper's scheme, "
    "one fit an image)"
)


def add_recipe_options(p, template_views: bool = True) -> None:
    """The fit recipe's flags (engine.matching.recipe.FitRecipe): ``--adapted-shape`` and, where
    pairs are compared, ``--template-views`` / ``--no-template-views``. Deprecated spellings
    still accepted: ``--adapt-shape`` (hidden) and ``--own-template`` (= --no-template-views)."""
    p.add_argument("--adapted-shape", action="store_true", help=ADAPT_HELP)
    p.add_argument("--adapt-shape", dest="adapted_shape", action="store_true", help=argparse.SUPPRESS)
    if template_views:
        p.add_argument("--template-views", action=argparse.BooleanOptionalAction, default=True, help=VIEWS_HELP)
        p.add_argument(
            "--own-template",
            dest="template_views",
            action="store_false",
            help="deprecated: the same as --no-template-views",
        )


def recipe_of(args):
    """The FitRecipe the parsed flags of ``add_recipe_options`` ask for."""
    from engine.matching.recipe import FitRecipe

    return FitRecipe(adapted_shape=args.adapted_shape, template_views=getattr(args, "template_views", False))


def _add_fit_options(p, prefix: str = "", who: str = "the image") -> None:
    dash = f"--{prefix}" if prefix else "--"
    p.add_argument(f"{dash}bbox", default=None, metavar="x,y,w,h", help=f"vehicle box in {who}")
    p.add_argument(
        f"{dash}intrinsics",
        default=None,
        metavar="fx,fy,cx,cy",
        help="camera intrinsics in pixels (default: fx = fy = 1.2 max(W, H), centred)",
    )
    p.add_argument(f"{dash}model", default=None, metavar="ID", help="template id (skips model choice)")
    p.add_argument(
        f"{dash}pose",
        default=None,
        metavar="JSON",
        help='pose JSON {"R", "t"} or {"azimuth_deg", "elevation_deg", "distance_m"} (needs the model)',
    )
    p.add_argument(
        f"{dash}view",
        default=None,
        choices=VIEWS,
        help=f"the end of the vehicle {who} shows, when known (a tunnel or gate camera): the pose search keeps "
        "only poses of that end",
    )


def register(sub) -> None:
    p = sub.add_parser("fit", help="fit template, pose, albedo and SH lighting to one image")
    p.add_argument("image", help="image file (PNG, JPEG, ...)")
    p.add_argument("--spectrum", choices=SPECTRA, default="visible")
    _add_fit_options(p)
    p.add_argument("--out", default=None, metavar="DIR", help="write overlay.png, rerendered.png, albedo.png")
    add_recipe_options(p, template_views=False)
    p.set_defaults(func=run_fit)

    m = sub.add_parser("match", help="compare two vehicle images by relighting (NMD, lower = more alike)")
    m.add_argument("reference", help="reference image file")
    m.add_argument("target", help="target image file")
    m.add_argument("--spectrum", choices=SPECTRA, default="visible")
    m.add_argument("--intrinsics", default=None, metavar="fx,fy,cx,cy", help="intrinsics of both images")
    _add_fit_options(m, "reference-", "the reference image")
    _add_fit_options(m, "target-", "the target image")
    from engine.matching.match import COMPARE, DEFAULT_COMPARE, METHODS

    m.add_argument("--method", choices=METHODS, default="full")
    m.add_argument(
        "--compare",
        choices=COMPARE,
        default=DEFAULT_COMPARE,
        help="compare the relit reference with the target re-rendered by its own fit (default) "
        "or with the target image",
    )
    m.add_argument(
        "--calibration",
        default=None,
        metavar="FILE",
        help="NMD calibration for p_same and the decision of the paper's methods and of --no-evidence "
        "(default: the packaged one of the spectrum)",
    )
    m.add_argument(
        "--evidence",
        default=None,
        metavar="FILE",
        help="evidence model deciding the full method from all cues (NMD, paint colour, shape, detail; "
        "default: the packaged one of the spectrum; engine.evidence)",
    )
    m.add_argument(
        "--no-evidence", action="store_true", help="decide by the NMD calibration alone, as the paper's methods do"
    )
    m.add_argument("--out", default=None, metavar="DIR", help="write relit.png, target_rerendered.png, residual.png")
    add_recipe_options(m)
    m.set_defaults(func=run_match)


def _fit_file(path: str, spectrum: str, bbox, intrinsics, model, pose, recipe, view=None):
    image = read_image(path, spectrum)
    return image, recipe.fit(image, spectrum, bbox=bbox, intrinsics=intrinsics, model=model, pose=pose, view=view)


def run_fit(args) -> dict:
    from engine.matching.previews import preview_albedo, preview_overlay, preview_rerendered

    image, fit = _fit_file(
        args.image, args.spectrum, args.bbox, args.intrinsics, args.model, args.pose, recipe_of(args), args.view
    )
    if args.out:
        out = Path(args.out)
        write_png(out / "overlay.png", preview_overlay(fit, image))
        write_png(out / "rerendered.png", preview_rerendered(fit, image))
        write_png(out / "albedo.png", preview_albedo(fit, image))
    return fit.to_json()


def run_match(args) -> dict:
    from app.services.evidence import model_for, pair_answer
    from engine.decision.calibration import default_calibration, load_calibration
    from engine.decision.residuals import part_residuals, preview_residual
    from engine.matching.match import match_fits, preview_relit, preview_target_rerendered

    # The calibration and the evidence model first: a bad file is refused before any fitting.
    cal = load_calibration(args.calibration, args.spectrum) if args.calibration else default_calibration(args.spectrum)
    evidence = SimpleNamespace(
        evidence=not args.no_evidence, evidence_file=args.evidence, nir_evidence_file=args.evidence
    )
    if evidence.evidence:
        model_for(evidence, args.spectrum)
    side = {}
    for name in ("reference", "target"):
        g = lambda k: getattr(args, f"{name}_{k}")  # noqa: E731
        side[name] = _fit_file(
            getattr(args, name),
            args.spectrum,
            g("bbox"),
            g("intrinsics") or args.intrinsics,
            g("model"),
            g("pose"),
            recipe_of(args),
            g("view"),
        )[1]
    res = match_fits(side["reference"], side["target"], args.method, args.compare)
    nmd = res.nmd if math.isfinite(res.nmd) else None
    parts = part_residuals(res, side["reference"], side["target"], args.compare)
    if args.out:
        out = Path(args.out)
        write_png(out / "relit.png", preview_relit(res, side["target"]))
        write_png(out / "target_rerendered.png", preview_target_rerendered(res, side["target"]))
        write_png(out / "residual.png", preview_residual(res, side["target"], parts))
    return {
        "nmd": nmd,
        **res.template_fields(),
        **pair_answer(evidence, side["reference"], side["target"], nmd, args.method, cal),
        "calibration": cal.summary(),
        "residuals": {"regions": parts["regions"], "most_different": parts["most_different"]},
        "method": args.method,
        "compare": args.compare,
        "common_pixels": res.common_pixels,
        "reference": side["reference"].to_json(),
        "target": side["target"].to_json(),
    }
