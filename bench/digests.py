"""Digests of five default fits and one handover signature: a refactor must leave them alone.

    .venv/bin/python bench/digests.py [--json OUT]

Fits (the service's default path, ``app.services.fitting.fit_upload`` with default Settings and
``template_views=True`` as match and enrollment call it: template views on, adapted shape off):
two apollo-dev/galleries images with their boxes.json box, one apollo-dev/pose image with its
manifest box and intrinsics, one cycles-dev/galleries image with its manifest box, and one
apollo-dev/galleries image without a box (the vehicle located). Each prints the sha256 of its
``fit_json`` (sorted keys) with ``timings_ms`` (wall times) and ``paint`` (added later, see
``IGNORED``) dropped, then of its own and its
template views' match albedo and crop arrays; floats as they are (the
fit is deterministic: two runs print the same digests). The signature is ``vmatch
signature``'s default (150 samples, nearest) of one apollo-dev/tunnel crop. Takes ~1 min.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


# Left out of the digest: wall times, and ``paint`` (added to the fit JSON by 69bd96c / a04d028,
# after the digests were first taken; derived from the albedo map, which the digest covers).
IGNORED = ("timings_ms", "paint")


def _strip_timings(obj):
    if isinstance(obj, dict):
        return {k: _strip_timings(v) for k, v in obj.items() if k not in IGNORED}
    if isinstance(obj, list):
        return [_strip_timings(v) for v in obj]
    return obj


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def cases() -> list[tuple[str, Path, dict]]:
    """(name, image path, FitOptions fields) of the five fits."""
    gal = DATA / "apollo-dev" / "galleries"
    boxes = json.loads((gal / "boxes.json").read_text())
    cyc = DATA / "cycles-dev" / "galleries"
    crec = json.loads((cyc / "manifest.json").read_text())["images"][0]
    pose = DATA / "apollo-dev" / "pose"
    rec = json.loads((pose / "manifest.json").read_text())["images"][0]
    k = rec["intrinsics"]
    csv = lambda v: ",".join(f"{x:g}" for x in v)  # noqa: E731
    return [
        ("apollo-gallery a0_0 box", gal / "a0/a0_0.png", {"bbox": csv(boxes["a0/a0_0.png"])}),
        ("apollo-gallery a1_2 box", gal / "a1/a1_2.png", {"bbox": csv(boxes["a1/a1_2.png"])}),
        (
            f"apollo-pose {rec['file']} box",
            pose / rec["file"],
            {"bbox": csv(rec["bbox"]), "intrinsics": csv((k["fx"], k["fy"], k["cx"], k["cy"]))},
        ),
        (f"cycles-gallery {crec['file']} box", cyc / crec["file"], {"bbox": csv(crec["bbox"])}),
        ("apollo-gallery a2_0 no box", gal / "a2/a2_0.png", {}),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, metavar="OUT", help="also write the digests as JSON")
    a = ap.parse_args()

    from app.core.config import Settings
    from app.services.fitting import FitOptions, fit_json, fit_upload
    from app.services.uploads import check_upload
    from engine.handover.assignment import read_crop
    from engine.handover.signatures import compute_signatures

    settings = Settings()
    out = {}
    for name, path, fields in cases():
        upload = check_upload(path.read_bytes(), path.name, settings.max_pixels)
        fit, _ = fit_upload(upload, FitOptions(**fields), settings, template_views=True)
        h = hashlib.sha256(_digest(_strip_timings(fit_json(fit))).encode())
        for f in (fit, *fit.template_views.values()):  # and the maps a match compares
            h.update(f.comparable_albedo().tobytes())
            h.update(f.crop.tobytes())
        out[name] = h.hexdigest()
        print(f"{out[name]}  fit {name}", flush=True)
    crop = sorted((DATA / "apollo-dev" / "tunnel" / "cam1").glob("*.png"))[0]
    sig = compute_signatures(read_crop(crop))
    out[f"signature {crop.name}"] = hashlib.sha256(sig.tobytes()).hexdigest()
    print(f"{out[f'signature {crop.name}']}  signature {crop.name}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
