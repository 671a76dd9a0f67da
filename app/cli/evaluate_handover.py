"""``vmatch evaluate handover DIR [--out REPORT_DIR]``: Jelača et al.'s Table 1 on a folder.

Prints ``{"methods": {NAME: {"accuracy", "ms_per_pair"}}, "details": ..., "dataset": ...}`` and,
with ``--out``, writes table.md, table.html, results.json, timing.json and
fig4_correlations.png (engine.evaluation.handover_eval).
"""

from __future__ import annotations

from app.cli.signature_cmd import _finite


def register(sub) -> None:
    from engine.evaluation.handover_eval import METHODS

    p = sub.add_parser("handover", help="Table 1 of Jelaca et al. (signatures vs 2-D correlation, eigenimages, SIFT)")
    p.add_argument("dir", help="handover folder (cam1/, cam2/, timing.json, optional truth.json)")
    p.add_argument("--out", default=None, help="folder for the report (tables, timings, Fig. 4 scatter)")
    p.add_argument(
        "--methods", default=",".join(METHODS), help=f"comma-separated subset of {', '.join(METHODS)} (default all)"
    )
    p.add_argument("--v-min", type=_finite, default=40.0, help="lowest plausible speed, km/h (default 40)")
    p.add_argument("--v-max", type=_finite, default=130.0, help="highest plausible speed, km/h (default 130)")
    p.add_argument(
        "--speed-tolerance",
        type=_finite,
        default=0.3,
        help="relative gate around the measured cam2 speed (default 0.3; 0 = off)",
    )
    p.set_defaults(func=run)


def run(args) -> dict:
    from app.cli import parse_methods
    from engine.evaluation.handover_eval import METHODS, evaluate_handover

    methods = parse_methods(args.methods, METHODS, "evaluate handover")
    return evaluate_handover(
        args.dir,
        args.out,
        methods=methods,
        v_min_kmh=args.v_min,
        v_max_kmh=args.v_max,
        speed_tolerance=args.speed_tolerance,
    )
