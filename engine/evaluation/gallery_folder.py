"""The galleries folder of the recognition experiment: layout, spectrum rule, ground truth.

``DIR/<vehicle_id>/<image>.(png|jpg|jpeg)``, one sub-folder per physical vehicle, optional
``DIR/spectrum.txt``; ``DIR/manifest.json`` (as engine.sim.galleries and the Cycles development
set write it) gives the known poses of the ablation; optional ``DIR/boxes.json`` (our
extension of the contract's layout) gives vehicle boxes, as a detector or an annotator
would: ``{"<vehicle_id>/<image>": [x, y, w, h], ...}`` in pixels; listed images are fitted
inside their box (``--bbox``), the others are located by the fit itself.

Spectrum rule (images of one spectrum are never compared with another): ``DIR/spectrum.txt``
says ``visible`` (default) or ``nir``; a vehicle folder may hold its own spectrum.txt, and
it must say the same. A nir set must hold grey images (one channel, or colour files whose
channels are equal); a visible set must not hold one-channel files. Anything else is a
"mixed spectra" error. Top-level files other than spectrum.txt (manifest.json, README) are
ignored; hidden files are ignored everywhere; any other non-image file inside a vehicle
folder is an error.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from engine.core.errors import InputError, NotFoundError
from engine.core.imageio import SPECTRA, channels_of, to_float

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
# A colour file counts as grey when its channels differ by at most this (8-bit levels) on
# all but 0.5 % of pixels: JPEG chroma noise of a grey frame stays below it.
GREY_TOLERANCE_LEVELS = 3
GREY_OUTLIER_FRACTION = 0.005


@dataclass
class GallerySet:
    """The images of a galleries folder, grouped by vehicle (sorted by name, deterministic)."""

    root: Path
    spectrum: str
    vehicle_ids: list[str]
    paths: list[Path]  # every image, vehicle after vehicle
    labels: np.ndarray  # (N,) vehicle index of each image

    @property
    def n_images(self) -> int:
        """Images in the folder."""
        return len(self.paths)

    @property
    def counts(self) -> np.ndarray:
        """Images per vehicle, in ``vehicle_ids`` order."""
        return np.bincount(self.labels, minlength=len(self.vehicle_ids))

    @property
    def images_per_vehicle(self) -> int:
        """m: the fewest images any vehicle has (gallery sizes run 1 … m−1)."""
        return int(self.counts.min())

    def image_names(self) -> list[str]:
        """``<vehicle_id>/<file>`` of each image, in folder order."""
        return [f"{p.parent.name}/{p.name}" for p in self.paths]


def _read_spectrum_file(path: Path) -> str:
    text = path.read_text(encoding="utf-8", errors="replace").strip().lower()
    if text not in SPECTRA:
        raise InputError(f"{path} must hold 'visible' or 'nir', not {text[:40]!r}")
    return text


def load_galleries(root: str | Path) -> GallerySet:
    """Scan a galleries folder and check its layout and spectrum (see module docstring)."""
    root = Path(root)
    if not root.exists():
        raise NotFoundError(f"galleries folder not found: {root}")
    if not root.is_dir():
        raise InputError(f"{root} is not a folder; expected DIR/<vehicle_id>/<image>.png")
    spec_file = root / "spectrum.txt"
    spectrum = _read_spectrum_file(spec_file) if spec_file.is_file() else "visible"
    entries = sorted(p for p in root.iterdir() if not p.name.startswith("."))
    folders = [p for p in entries if p.is_dir()]
    loose = [p for p in entries if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if not folders:
        if loose:
            raise InputError(
                f"{root} holds images but no vehicle folders; put each vehicle's images "
                f"in its own sub-folder, DIR/<vehicle_id>/<image>.png"
            )
        raise InputError(f"{root} holds no vehicle folders; expected DIR/<vehicle_id>/<image>.png")
    if loose:
        raise InputError(f"{loose[0]} lies beside the vehicle folders; every image must be inside its vehicle's folder")
    vehicle_ids, paths, labels = [], [], []
    for folder in folders:
        own = folder / "spectrum.txt"
        if own.is_file():
            s = _read_spectrum_file(own)
            if s != spectrum:
                raise InputError(
                    f"mixed spectra: {own} says {s} but {root} is {spectrum}; images of "
                    f"one spectrum are never compared with another"
                )
        images = []
        for p in sorted(folder.iterdir()):
            if p.name.startswith(".") or p.name == "spectrum.txt":
                continue
            if p.is_dir():
                raise InputError(
                    f"{p} is a folder inside vehicle folder {folder.name}; the layout "
                    f"is DIR/<vehicle_id>/<image>.png, one level deep"
                )
            if p.suffix.lower() not in IMAGE_SUFFIXES:
                raise InputError(
                    f"{p} is not a PNG or JPEG image; a vehicle folder holds only images (and an optional spectrum.txt)"
                )
            images.append(p)
        if len(images) < 2:
            what = "no images" if not images else "only one image"
            raise InputError(
                f"vehicle folder {folder.name} holds {what}; recognition needs at least "
                f"two per vehicle (a probe and a gallery image)"
            )
        vehicle_ids.append(folder.name)
        paths += images
        labels += [len(vehicle_ids) - 1] * len(images)
    if len(vehicle_ids) < 2:
        raise InputError(f"{root} holds one vehicle folder; recognition needs at least two vehicles")
    return GallerySet(root, spectrum, vehicle_ids, paths, np.asarray(labels, dtype=np.int64))


BOXES_FILE = "boxes.json"


def load_boxes(gallery: GallerySet) -> dict[str, tuple[float, float, float, float]]:
    """The vehicle boxes of ``DIR/boxes.json`` per image name (``vehicle/file``), {} without
    the file. Each value must be four finite numbers x, y, w, h with w, h > 0 and name an
    image of the set (a stale name is an error, not silently ignored); whether a box lies
    inside its image is checked when the image is read (``check_box``)."""
    path = gallery.root / BOXES_FILE
    if not path.is_file():
        return {}
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except ValueError:
        raise InputError(f'{path} is not valid JSON; expected {{"<vehicle_id>/<image>": [x, y, w, h]}}') from None
    if not isinstance(raw, dict):
        raise InputError(f'{path} must map image names to boxes: {{"<vehicle_id>/<image>": [x, y, w, h]}}')
    names = set(gallery.image_names())
    out = {}
    for name, box in raw.items():
        if name not in names:
            raise InputError(f"{path} gives a box for {name!r}, which is not an image of the set")
        try:
            x, y, w, h = (float(v) for v in box)
        except (TypeError, ValueError):
            raise InputError(f"{path}: the box of {name} must be four numbers [x, y, w, h]") from None
        if not all(np.isfinite([x, y, w, h])) or w <= 0 or h <= 0:
            raise InputError(f"{path}: the box of {name} must have a positive width and height")
        out[name] = (x, y, w, h)
    return out


def check_box(name: str, box, width: int, height: int) -> None:
    """InputError unless ``box`` [x, y, w, h] lies inside a ``width`` x ``height`` image
    (half a pixel of slack, as the fit's own check)."""
    x, y, w, h = box
    if x < -0.5 or y < -0.5 or x + w > width + 0.5 or y + h > height + 0.5:
        raise InputError(
            f"{BOXES_FILE}: the box {x:g},{y:g},{w:g},{h:g} of {name} lies outside its {width}x{height} image"
        )


def read_gallery_image(path: Path, spectrum: str) -> tuple[np.ndarray, bytes]:
    """Decode one gallery image in the engine convention, enforcing the spectrum rule.

    Returns (image, file bytes). InputError for unreadable files and spectrum mismatches.
    """
    data = path.read_bytes()
    raw = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if raw is None or raw.size == 0:
        raise InputError(f"{path} is not a readable PNG or JPEG image")
    channels = 1 if raw.ndim == 2 else raw.shape[2]
    colour_channels = 3 if channels >= 3 else 1
    if spectrum == "visible" and colour_channels == 1:
        raise InputError(
            f"mixed spectra: {path} is a one-channel (grey) image but the set is "
            f"visible; write 'nir' into DIR/spectrum.txt for a near-infrared set"
        )
    if spectrum == "nir" and colour_channels == 3 and not _is_grey(raw[:, :, :3]):
        raise InputError(
            f"mixed spectra: {path} is a colour image but the set is nir "
            f"(DIR/spectrum.txt); a near-infrared set holds grey images only"
        )
    return to_float(raw, channels_of(spectrum), name=str(path)), data


def _is_grey(bgr: np.ndarray) -> bool:
    a = bgr.astype(np.int32)
    if bgr.dtype == np.uint16:
        a = a // 257
    spread = a.max(axis=2) - a.min(axis=2)
    return float(np.mean(spread > GREY_TOLERANCE_LEVELS)) <= GREY_OUTLIER_FRACTION


@dataclass(frozen=True)
class KnownView:
    """Ground truth of one image for the known-pose ablation: template id, pose, intrinsics."""

    model: str
    pose: dict
    intrinsics: tuple[float, float, float, float] | None

    def fit_kwargs(self, width: int, height: int) -> dict:
        """``fit_image`` keyword arguments for this view (model, pose, intrinsics sized to the image)."""
        from engine.core.camera import Intrinsics

        K = None if self.intrinsics is None else Intrinsics(*self.intrinsics, width, height)
        return {"model": self.model, "pose": self.pose, "intrinsics": K}

    def tag(self) -> str:
        """A short hash of model, pose and intrinsics (part of the cache key)."""
        return hashlib.sha256(
            json.dumps([self.model, self.pose, self.intrinsics], sort_keys=True, default=str).encode()
        ).hexdigest()[:16]


def load_known_views(gallery: GallerySet) -> dict[str, KnownView]:
    """Per image (``vehicle/file`` name) the model and pose from ``DIR/manifest.json``, the
    ground truth that engine.sim.galleries and the Cycles development set write: ``images`` =
    [{"file", "pose": {"R", "t"}, "intrinsics"?: {fx, fy, cx, cy}, "template"?}], the model
    being the image's ``template`` or its vehicle's ``template``/``category`` in ``vehicles``.
    The fit then skips model choice and pose search (it only estimates albedo and lighting),
    which separates pose errors from matching errors."""
    from engine.templates.registry import list_templates

    path = gallery.root / "manifest.json"
    if not path.is_file():
        raise InputError(f"known poses need {path} (images with their model and pose)")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        records = {r["file"]: r for r in manifest["images"]}
    except (ValueError, KeyError, TypeError):
        raise InputError(f"{path} has no 'images' list of {{'file', 'pose'}} records") from None
    vehicles = {v.get("vehicle_id"): v for v in manifest.get("vehicles", []) if isinstance(v, dict)}
    ids = {t.id for t in list_templates()}
    out = {}
    for name in gallery.image_names():
        rec = records.get(name)
        if rec is None or "pose" not in rec:
            raise InputError(f"{path} gives no pose for {name}")
        veh = vehicles.get(rec.get("vehicle_id", name.split("/")[0]), {})
        out[name] = manifest_view(rec, veh, ids, f"{path} for {name}")
    return out


def manifest_view(rec: dict, vehicle: dict, template_ids: set[str], where: str) -> KnownView:
    """The known view of one manifest image record ``rec`` (with ``"pose"``) of ``vehicle``: the
    model is the image's ``template``, else the vehicle's ``template``, else its ``category``,
    and must be one of ``template_ids`` (InputError naming ``where`` otherwise); intrinsics
    from the record's ``{fx, fy, cx, cy}`` when it has them. Shared by ``load_known_views``
    and the benchmarks that read a flat manifest (bench_paint_colour ``--true-pose``)."""
    model = rec.get("template") or vehicle.get("template") or vehicle.get("category")
    if model not in template_ids:
        raise InputError(f"{where} names no known template (got {model!r})")
    k = rec.get("intrinsics")
    K = None if not k else tuple(float(k[c]) for c in ("fx", "fy", "cx", "cy"))
    return KnownView(model, rec["pose"], K)
