"""``vmatch evaluate verification DIR [--out REPORT_DIR] [--save-calibration FILE]``.

Same / different decisions on a galleries folder (engine.evaluation.verification_eval: every
same-vehicle pair and as many seeded different-vehicle pairs). Prints ``{"pairs": {"same", "different"},
"methods": {NAME: {"auc", "eer", "tar_at_far": {"0.01", "0.001"}, "ece", "decision_error",
"unsure_fraction", ...}}, ...}`` and writes the report folder (index.html, results.json,
table.md, roc.png, reliability.png, nmd_hist.png; default ``./reports/verification-<DIR name>``
or under ``$VMATCH_REPORTS_DIR``). ``--calibration FILE`` measures ECE and decisions with that
calibration instead of the packaged default of the folder's spectrum; ``--save-calibration FILE``
writes the calibration made from this folder (serve it with ``VMATCH_CALIBRATION_FILE`` or
``PUT /v1/calibrations/{spectrum}``). Fits are cached as for ``evaluate recognition``.
``"evidence"`` (with "full" among ``--methods``; ``--evidence FILE``, ``--no-evidence`` as for
``evaluate recognition``): each cue alone and fused, AUC, EER, ECE, decision error, unsure share
and the same-colour pairs called same. ``--save-evidence FILE`` writes an evidence model fitted
on every image pair of this folder (the packaged defaults are made so: see
engine/evidence/calibrations/README.md).
"""

from __future__ import annotations

from pathlib import Path

from engine.core.errors import InputError


def register(sub) -> None:
    from app.cli.evaluate_recognition import add_evidence_options, add_fit_options
    from engine.decision.calibration import DEFAULT_DIFFERENT_AT, DEFAULT_SAME_AT
    from engine.evaluation.recognition_eval import METHODS

    p = sub.add_parser("verification", help="same/different decisions, ROC, EER, calibration on a folder of galleries")
    p.add_argument("dir", help="galleries folder: DIR/<vehicle_id>/<image>.png, optional DIR/spectrum.txt")
    p.add_argument(
        "--out",
        default=None,
        help="report folder (default $VMATCH_REPORTS_DIR or ./reports, then verification-<DIR name>)",
    )
    p.add_argument(
        "--save-calibration",
        default=None,
        metavar="FILE",
        help="write the calibration made from this folder's pairs (JSON)",
    )
    p.add_argument(
        "--calibration",
        default=None,
        metavar="FILE",
        help="measure with this calibration (default: the packaged one of the folder's spectrum)",
    )
    p.add_argument(
        "--methods", default=",".join(METHODS), help=f"comma-separated subset of {', '.join(METHODS)} (default all)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the different-vehicle pair sample (default 0)")
    p.add_argument(
        "--same-at",
        type=float,
        default=DEFAULT_SAME_AT,
        help=f"saved calibration: p_same at or above which a pair is 'same' (default {DEFAULT_SAME_AT})",
    )
    p.add_argument(
        "--different-at",
        type=float,
        default=DEFAULT_DIFFERENT_AT,
        help=f"saved calibration: p_same at or below which a pair is 'different' (default {DEFAULT_DIFFERENT_AT})",
    )
    p.add_argument(
        "--save-evidence",
        default=None,
        metavar="FILE",
        help="write an evidence model (vmatch-evidence-1) fitted on every image pair of this folder",
    )
    add_fit_options(p)
    add_evidence_options(p)
    p.set_defaults(func=run)


def run(args) -> dict:
    from app.cli import parse_methods
    from app.cli.evaluate_recognition import cache_dir, evidence_of, progress_mode, reports_base, workers_of
    from app.cli.fit_cmd import recipe_of
    from engine.decision.calibration import load_calibration
    from engine.evaluation.recognition_eval import METHODS
    from engine.evaluation.verification_eval import run_verification

    methods = parse_methods(args.methods, METHODS, "evaluate verification")
    if not 0 <= args.different_at < args.same_at <= 1:
        raise InputError("--different-at must lie below --same-at, both in [0, 1]")
    calibration = load_calibration(args.calibration) if args.calibration else None
    save = Path(args.save_calibration).expanduser() if args.save_calibration else None
    if save is not None and save.is_dir():
        raise InputError(f"--save-calibration {save} is a folder; give a file name such as {save / 'calibration.json'}")
    save_ev = Path(args.save_evidence).expanduser() if args.save_evidence else None
    if save_ev is not None and save_ev.is_dir():
        raise InputError(f"--save-evidence {save_ev} is a folder; give a file name such as {save_ev / 'visible.json'}")
    if args.out:
        out = Path(args.out)
    else:
        base = reports_base()
        suffix = "-known-poses" if args.known_poses else "-no-boxes" if args.no_boxes else ""
        suffix += "-adapted-shape" if args.adapted_shape and not args.known_poses else ""
        out = base / f"verification-{Path(args.dir).resolve().name or 'galleries'}{suffix}"
    result = run_verification(
        args.dir,
        methods=methods,
        cache_dir=cache_dir(args),
        out_dir=out,
        progress=progress_mode(),
        use_boxes=not args.no_boxes,
        calibration=calibration,
        seed=args.seed,
        thresholds=(args.different_at, args.same_at),
        known_poses=args.known_poses,
        recipe=recipe_of(args),
        workers=workers_of(args),
        evidence=evidence_of(args),
        make_evidence=save_ev is not None,
    )
    _save(result, "evidence", "evidence model", save_ev)
    _save(result, "calibration", "calibration", save)
    return result


def _save(result: dict, kind: str, what: str, path: Path | None) -> None:
    """Write the record the run made (``result["made_<kind>"]``, always taken out) to ``path``."""
    made = result.pop(f"made_{kind}")
    if path is None:
        return
    if made is None:
        raise InputError(f"no {what} could be made: too few comparable same and different pairs")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(made.dumps(), encoding="utf-8")
    result[f"saved_{kind}"] = str(path)
