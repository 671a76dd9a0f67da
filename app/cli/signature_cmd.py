"""``vmatch signature IMAGE`` and ``vmatch handover DIR``: Jelača et al.'s tunnel handover.

``signature`` prints the four projection-profile signatures of one grey crop (see
engine.handover.signatures for the conventions); ``handover`` matches the vehicles entering cam2 to those
that left cam1 in a handover folder (layout and gates: engine.handover.assignment, the contract) with
the fused method (engine.handover.batch, the default) or the paper's (``--method jelaca``, unchanged).
"""

from __future__ import annotations

import math


def _finite(text: str) -> float:
    import argparse

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def register(sub) -> None:
    p = sub.add_parser("signature", help="print the four projection-profile signatures of a vehicle crop")
    p.add_argument("image", help="vehicle crop (png, jpg, ...); colour is turned to grey")
    p.add_argument("--length", type=int, default=150, help="samples per signature (default 150)")
    p.add_argument(
        "--interpolation",
        choices=("nearest", "linear"),
        default="nearest",
        help="resampling to --length (default nearest, as in the paper)",
    )
    p.set_defaults(func=run_signature)

    h = sub.add_parser(
        "handover",
        help="match cam2 vehicles (templates) to cam1 vehicles (candidates); "
        "`vmatch handover replay DIR` streams a folder to a running server",
    )
    h.add_argument("dir", help="handover folder: cam1/*.png, cam2/*.png, timing.json (or the word replay)")
    h.add_argument("replay_dir", nargs="?", default=None, help=argparse_suppress())
    h.add_argument(
        "--method",
        choices=("fused", "jelaca"),
        default="fused",
        help="fused = learned timing likelihood + appearance, close calls re-ranked (default); "
        "jelaca = the paper's speed gate and signature score, unchanged",
    )
    h.add_argument("--no-rerank", action="store_true", help="fused: leave the close calls to stage 1")
    h.add_argument(
        "--directions",
        type=int,
        choices=(2, 4),
        default=4,
        help="2 = vertical + horizontal signatures, 4 = also both diagonals (default)",
    )
    h.add_argument(
        "--camera-distance",
        type=_finite,
        default=None,
        help="metres between the cameras (default: timing.json's camera_distance_m, else 500)",
    )
    h.add_argument("--v-min", type=_finite, default=40.0, help="lowest plausible speed, km/h (default 40)")
    h.add_argument("--v-max", type=_finite, default=130.0, help="highest plausible speed, km/h (default 130)")
    h.add_argument(
        "--speed-tolerance",
        type=_finite,
        default=0.3,
        help="jelaca: relative gate around the measured cam2 speed (0.3 = +-30%%; 0 = off)",
    )
    from app.cli.handover_replay import add_arguments

    add_arguments(h)
    h.set_defaults(func=run_handover)


def run_signature(args) -> dict:
    from engine.handover.assignment import read_crop
    from engine.handover.signatures import compute_signatures, signatures_dict

    sig = compute_signatures(read_crop(args.image), args.length, args.interpolation)
    return signatures_dict(sig)


def argparse_suppress():
    import argparse

    return argparse.SUPPRESS


def run_handover(args) -> dict:
    from engine.handover.batch import handover_folder

    if args.replay_dir is not None:
        if args.dir != "replay":
            from app.cli import CliError

            raise CliError(
                f"vmatch handover: unexpected argument {args.replay_dir!r} (did you mean `vmatch handover replay DIR`?)"
            )
        from app.cli.handover_replay import replay

        return replay(args.replay_dir, args.rate, args.server, args.api_key)

    res = handover_folder(
        args.dir,
        method=args.method,
        directions=args.directions,
        camera_distance_m=args.camera_distance,
        v_min_kmh=args.v_min,
        v_max_kmh=args.v_max,
        speed_tolerance=args.speed_tolerance,
        rerank=not args.no_rerank,
    )
    if "fused" in res:
        res["fused"].pop("order", None)
    return res
