"""``vmatch evaluate recognition DIR [--out REPORT_DIR]``: Hou et al.'s recognition experiment.

Prints ``{"methods": {NAME: {"rank1_by_gallery_size": {"1": rate, ...}, "cmc_k1": [r1 … r5]}},
"n_vehicles", "n_images", "spectrum", "timings_s", "failed_fits", "report"}`` and writes the
report folder (index.html, results.json, table.md, similarity / rate-vs-k / CMC plots; default
``./reports/recognition-<DIR name>``, or under ``$VMATCH_REPORTS_DIR``). Fits are cached by image
content under ``$VMATCH_CACHE_DIR`` (default ``~/.cache/vmatch/fits``), so reruns cost little.
``--known-poses`` fits with the ground-truth model and pose of ``DIR/manifest.json`` (as
engine.sim.galleries and the Cycles set write it): an ablation without pose-search errors.
An optional ``DIR/boxes.json`` ``{"<vehicle_id>/<image>": [x, y, w, h]}`` gives vehicle boxes
(a detector's or an annotator's; engine.sim.galleries writes one): those images are fitted inside
their box; ``--no-boxes`` ignores the file and locates every vehicle.
With "full" among ``--methods`` the output also holds ``"evidence"``: each cue alone (nmd,
colour, shape) and their fusion, rank-1 with the gallery model at every k, mAP, EER
(engine.evaluation.evidence_eval), scored by the packaged evidence model of the folder's
spectrum or ``--evidence FILE``; ``--no-evidence`` leaves it out.
See engine.evaluation.recognition_eval for the protocol and the folder rules.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DEFAULT_CACHE = Path("~/.cache/vmatch/fits")


def register(sub) -> None:
    from engine.evaluation.recognition_eval import METHODS

    p = sub.add_parser("recognition", help="Hou et al.'s recognition experiment on a folder of galleries")
    p.add_argument("dir", help="galleries folder: DIR/<vehicle_id>/<image>.png, optional DIR/spectrum.txt")
    p.add_argument(
        "--out",
        default=None,
        help="report folder (default $VMATCH_REPORTS_DIR or ./reports, then recognition-<DIR name>)",
    )
    p.add_argument(
        "--methods", default=",".join(METHODS), help=f"comma-separated subset of {', '.join(METHODS)} (default all)"
    )
    add_fit_options(p)
    add_evidence_options(p)
    p.set_defaults(func=run)


def add_evidence_options(p) -> None:
    """The evidence ablation (engine.evaluation.evidence_eval; shared with ``evaluate verification``)."""
    p.add_argument(
        "--evidence",
        default=None,
        metavar="FILE",
        help="evidence model (vmatch-evidence-1 JSON) for the cue ablation and the fused row "
        "(default: engine/evidence/calibrations/<spectrum>.json; on when 'full' is among --methods)",
    )
    p.add_argument("--no-evidence", action="store_true", help="leave out the evidence ablation (cues alone, fused)")


def evidence_of(args):
    """The ``evidence`` argument of the experiments: False, a loaded model, or None (the packaged default)."""
    from app.cli import CliError

    if args.no_evidence:
        if args.evidence:
            raise CliError("--evidence and --no-evidence exclude each other")
        return False
    if not args.evidence:
        return None
    from engine.evidence.fusion import load_evidence

    return load_evidence(args.evidence)


def add_fit_options(p) -> None:
    """How a galleries folder is fitted (shared with ``evaluate verification``): the fit
    cache, and the known-poses / no-boxes ablations."""
    p.add_argument(
        "--cache-dir", default=None, help="fit cache folder (default $VMATCH_CACHE_DIR or ~/.cache/vmatch/fits)"
    )
    p.add_argument("--no-cache", action="store_true", help="fit every image again and store nothing")
    p.add_argument(
        "--known-poses",
        action="store_true",
        help="ablation: fit with the model and pose of DIR/manifest.json (no pose search)",
    )
    p.add_argument(
        "--no-boxes", action="store_true", help="ignore DIR/boxes.json and locate every vehicle without a box"
    )
    from app.cli.fit_cmd import add_recipe_options

    add_recipe_options(p)
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="processes fitting images at once (default: every core, here "
        f"{os.cpu_count() or 1}); 1 fits in this process",
    )


def workers_of(args) -> int:
    """``--workers``, default every core; CliError below 1."""
    from app.cli import CliError

    n = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise CliError("--workers must be 1 or more")
    return n


def progress_mode() -> str:
    """A tqdm bar on a terminal, else periodic log lines with the time left (engine.evaluation.parallel)."""
    return "bar" if sys.stderr.isatty() else "log"


def default_report_dir(
    gallery_dir: str, known_poses: bool = False, no_boxes: bool = False, adapted_shape: bool = False
) -> Path:
    base = reports_base()
    name = Path(gallery_dir).resolve().name or "galleries"
    suffix = "-known-poses" if known_poses else "-no-boxes" if no_boxes else ""
    return base / f"recognition-{name}{suffix}{'-adapted-shape' if adapted_shape and not known_poses else ''}"


def _settings():
    """The ``VMATCH_`` settings; a bad one is one line (CliError), as any user mistake."""
    from pydantic import ValidationError

    from app.cli import CliError
    from app.core.config import Settings

    try:
        return Settings()
    except ValidationError as exc:
        err = exc.errors()[0]
        raise CliError(f"bad setting: {err['loc'][0]}: {err['msg']}") from None


def reports_base() -> Path:
    """Where reports go by default: the ``reports_dir`` setting (``VMATCH_REPORTS_DIR``, ./reports)."""
    return Path(_settings().reports_dir)


def cache_dir(args) -> Path | None:
    """The fit cache folder: ``--cache-dir``, else the ``cache_dir`` setting (``VMATCH_CACHE_DIR``),
    else ``~/.cache/vmatch/fits``; None with ``--no-cache``."""
    if args.no_cache:
        return None
    return Path(args.cache_dir or _settings().cache_dir or DEFAULT_CACHE).expanduser()


def run(args) -> dict:
    from app.cli import parse_methods
    from app.cli.fit_cmd import recipe_of
    from engine.evaluation.recognition_eval import METHODS, run_recognition

    methods = parse_methods(args.methods, METHODS, "evaluate recognition")
    out = (
        Path(args.out)
        if args.out
        else default_report_dir(args.dir, args.known_poses, args.no_boxes, args.adapted_shape)
    )
    return run_recognition(
        args.dir,
        methods=methods,
        cache_dir=cache_dir(args),
        out_dir=out,
        progress=progress_mode(),
        known_poses=args.known_poses,
        use_boxes=not args.no_boxes,
        recipe=recipe_of(args),
        workers=workers_of(args),
        evidence=evidence_of(args),
    )
