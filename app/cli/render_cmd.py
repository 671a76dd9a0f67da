"""``vmatch render MODEL --azimuth A --elevation E --distance D --out FILE.png``: a synthetic image.

Draws a template with the project's renderer and image model (``engine.sim.synth.render_image``)
and prints ``{"pose": {R, t, azimuth_deg, elevation_deg, distance_m}, "intrinsics": {...}}``
plus what else it used (model, spectrum, albedo, sh, bbox). The camera stands at
(azimuth, elevation, distance) from the vehicle's origin and looks at the vehicle's centre
(0, 0, height / 2) with no roll. Worked number: ``vmatch render sedan --azimuth 90
--elevation 0 --distance 10`` puts the camera at (0, 10, 0) on the sedan's left, the front
to the image's left; its origin (0, 0, 0), on the ground, projects to (319.5, 295.2).

Lighting: ``--sh JSON`` (a list of C lists of 9 coefficients in the contract's order, C = 3
for visible and 1 for nir) or the friendlier ``--light-azimuth/--light-elevation/
--light-intensity/--ambient`` (a distant light in image terms, see
``engine.core.sh.direction_from_angles``; default: from the upper left, 45 degrees towards
the camera, intensity 0.8, ambient 0.3).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

DEFAULT_LIGHT = {"light_azimuth": 120.0, "light_elevation": 45.0, "light_intensity": 0.8, "ambient": 0.3}
DEFAULT_ALBEDO = {"visible": "0.6,0.1,0.1", "nir": "0.5"}


def register(sub) -> None:
    p = sub.add_parser("render", help="render a template into a synthetic test image")
    p.add_argument("model", help="template id (see 'vmatch models')")
    p.add_argument("--azimuth", type=float, required=True, help="degrees; 0 = front, 90 = left side, 180 = rear")
    p.add_argument("--elevation", type=float, required=True, help="degrees above the ground plane")
    p.add_argument("--distance", type=float, required=True, help="metres from the vehicle's origin to the camera")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--intrinsics", default=None, help="fx,fy,cx,cy in pixels (default: the contract's)")
    p.add_argument("--fx", type=float, default=None, help="focal length in pixels (fx = fy), centre as default")
    p.add_argument("--spectrum", default="visible", choices=("visible", "nir"))
    p.add_argument("--albedo", default=None, help="body albedo R,G,B (nir: one number); default 0.6,0.1,0.1 / 0.5")
    p.add_argument("--sh", default=None, help="lighting as JSON: C lists of 9 SH coefficients")
    p.add_argument(
        "--light-azimuth", type=float, default=None, help="degrees in the image, 0 = from the right, 90 = from the top"
    )
    p.add_argument(
        "--light-elevation", type=float, default=None, help="degrees towards the camera (90 = from the camera)"
    )
    p.add_argument("--light-intensity", type=float, default=None)
    p.add_argument("--ambient", type=float, default=None)
    p.add_argument("--background", default="black", choices=("black", "grey", "gradient", "clutter"))
    p.add_argument("--noise", type=float, default=0.0, help="Gaussian noise std (intensity units)")
    p.add_argument("--highlight", type=float, default=0.0, help="specular highlight strength")
    p.add_argument("--shadow", action="store_true", help="darken the ground under the vehicle")
    p.add_argument("--blur", type=float, default=0.0, help="Gaussian blur sigma in pixels")
    p.add_argument("--seed", type=int, default=0, help="seed of background clutter and noise")
    p.add_argument("--lod", default="render", choices=("render", "search"), help="mesh level of detail")
    p.add_argument(
        "--gbuffer-out",
        default=None,
        help="folder for mask.png, part.png (part id, 255 outside), edges.png, normals.npy, depth.npy",
    )
    p.set_defaults(func=run)


def run(args) -> dict:
    import numpy as np

    from engine.core.camera import Intrinsics, look_at
    from engine.core.errors import InputError
    from engine.core.imageio import channels_of, write_png
    from engine.sim.synth import render_image
    from engine.templates.registry import get_template

    for name in ("azimuth", "elevation", "distance", "noise", "highlight", "blur"):
        if not math.isfinite(getattr(args, name)):
            raise InputError(f"--{name} must be a finite number")
    if not (16 <= args.width <= 4096 and 16 <= args.height <= 4096):
        raise InputError("--width and --height must lie between 16 and 4096 pixels")
    for name in ("noise", "highlight", "blur"):
        if getattr(args, name) < 0:
            raise InputError(f"--{name} must not be negative")
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError(f"--out must name a .png file, got {args.out!r}")
    if not out.parent.is_dir():
        raise InputError(f"--out folder {str(out.parent)!r} does not exist")

    C = channels_of(args.spectrum)
    template = get_template(args.model)
    K = _intrinsics(args, Intrinsics)
    albedo = parse_albedo(args.albedo or DEFAULT_ALBEDO[args.spectrum], C)
    sh = _lighting(args, C)
    height = template.dimensions_m[2]
    pose = look_at(args.azimuth % 360.0, args.elevation, args.distance, target=(0.0, 0.0, height / 2))
    synth = render_image(
        template,
        pose,
        K,
        albedo,
        sh,
        lod=args.lod,
        background=args.background,
        noise_std=args.noise,
        highlight=args.highlight,
        shadow=args.shadow,
        blur_px=args.blur,
        seed=args.seed,
    )
    g = synth.gbuf
    if g.bbox is None:
        raise InputError("the vehicle is not in the image at this pose; check --distance and the intrinsics")
    write_png(out, synth.image)
    if args.gbuffer_out:
        _write_gbuffers(Path(args.gbuffer_out), g, np)
    return {
        "pose": pose.to_dict(),
        "intrinsics": K.to_dict(),
        "model": template.id,
        "spectrum": args.spectrum,
        "width": K.width,
        "height": K.height,
        "albedo": [float(a) for a in albedo],
        "sh": np.asarray(sh).tolist(),
        "bbox": list(g.bbox),
        "image": str(out),
    }


def _intrinsics(args, Intrinsics):
    from engine.core.errors import InputError

    if args.intrinsics and args.fx is not None:
        raise InputError("give either --intrinsics or --fx, not both")
    if args.intrinsics:
        return Intrinsics.parse(args.intrinsics, args.width, args.height)
    K = Intrinsics.default(args.width, args.height)
    if args.fx is not None:
        if not (math.isfinite(args.fx) and args.fx > 0):
            raise InputError("--fx must be a positive number of pixels")
        K = Intrinsics(args.fx, args.fx, K.cx, K.cy, K.width, K.height)
    return K


def parse_albedo(text: str, channels: int) -> list[float]:
    """``"R,G,B"`` (or one number, repeated) -> ``channels`` finite albedos in [0, 1]."""
    from engine.core.errors import InputError

    try:
        vals = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise InputError(f"--albedo must be numbers separated by commas, got {text!r}") from None
    if len(vals) == 1:
        vals = vals * channels
    if len(vals) != channels:
        raise InputError(f"--albedo needs {channels} number(s) for this spectrum, got {len(vals)}")
    if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in vals):
        raise InputError("--albedo values must lie between 0 and 1")
    return vals


def parse_sh(text: str, channels: int):
    """``--sh`` JSON -> (channels, 9) array; one list is repeated for every channel."""
    import numpy as np

    from engine.core.errors import InputError

    try:
        data = json.loads(text)
    except (json.JSONDecodeError, TypeError):
        raise InputError("--sh is not valid JSON (expected a list of lists of 9 numbers)") from None
    if isinstance(data, list) and len(data) == 9 and all(_is_number(x) for x in data):
        data = [data]
    ok = (
        isinstance(data, list)
        and len(data) in (1, channels)
        and all(isinstance(c, list) and len(c) == 9 and all(_is_number(x) for x in c) for c in data)
    )
    if not ok:
        raise InputError(f"--sh must be {channels} list(s) of 9 numbers (one per channel)")
    sh = np.asarray(data, dtype=np.float64)
    if not np.isfinite(sh).all():
        raise InputError("--sh holds a non-finite number")
    return np.repeat(sh, channels, axis=0) if len(sh) == 1 else sh


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _lighting(args, channels: int):
    import numpy as np

    from engine.core.errors import InputError
    from engine.core.sh import direction_from_angles, sh_from_light

    given = {k: getattr(args, k) for k in DEFAULT_LIGHT if getattr(args, k) is not None}
    if args.sh is not None:
        if given:
            raise InputError("give either --sh or the --light-* / --ambient options, not both")
        return parse_sh(args.sh, channels)
    light = {**DEFAULT_LIGHT, **given}
    if not all(math.isfinite(v) for v in light.values()):
        raise InputError("light angles, intensity and ambient must be finite numbers")
    if light["light_intensity"] < 0 or light["ambient"] < 0:
        raise InputError("--light-intensity and --ambient must not be negative")
    d = direction_from_angles(light["light_azimuth"], light["light_elevation"])
    sh = sh_from_light(d, light["light_intensity"], light["ambient"])
    return np.repeat(sh, channels, axis=0)


def _write_gbuffers(folder: Path, g, np) -> None:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / "mask.png"), g.mask.astype(np.uint8) * 255)
    part = np.where(g.mask, g.part, 255).astype(np.uint8)
    cv2.imwrite(str(folder / "part.png"), part)
    cv2.imwrite(str(folder / "edges.png"), g.edges.astype(np.uint8) * 255)
    np.save(folder / "normals.npy", np.asarray(g.normals, dtype=np.float32))
    np.save(folder / "depth.npy", np.asarray(g.depth, dtype=np.float32))
