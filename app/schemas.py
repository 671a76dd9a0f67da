"""Request and response models of the HTTP API (what /docs shows).

Shapes follow ``CONTRACT.md``; extra fields the engine adds to a fit result are passed
through (``extra="allow"``) so the API grows with the engine without breaking clients.
"""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

# The models of decisions (calibrations, the evidence, residuals) live in app.schemas_decision;
# imported here so every response model can still be imported from app.schemas.
from app.schemas_decision import (  # noqa: F401
    CalibrationIn,
    CalibrationOut,
    CalibrationsOut,
    CalibrationSummary,
    CueOut,
    Decision,
    EvidenceOut,
    RegionResidual,
    Residuals,
    Spectrum,
)

JobState = Literal["queued", "running", "done", "failed"]
MatchMethod = Literal["full", "uniform_albedo", "average_texture", "no_illumination"]


class ErrorOut(BaseModel):
    detail: str = Field(..., description="one sentence a user understands", examples=["gallery 'a1b2' does not exist"])


class HealthOut(BaseModel):
    status: Literal["ok"]
    renderer: str = Field(..., description="GL_RENDERER of the headless OpenGL context")
    version: str


class ModelOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    id: str
    category: str
    triangles: int
    dimensions_m: list[float] = Field(..., description="[length, width, height] in metres")


class PoseOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    R: list[list[float]] = Field(..., description="3x3 rotation, vehicle -> camera (X_cam = R X + t)")
    t: list[float] = Field(..., description="translation in metres")
    azimuth_deg: float
    elevation_deg: float
    distance_m: float


class IntrinsicsOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    fx: float
    fy: float
    cx: float
    cy: float


class ShapeOut(BaseModel):
    params: dict[str, float] = Field(..., description="shape parameters (scales of the template's own proportions)")
    dimensions_m: list[float] = Field(..., description="length, width, height in metres")


class CandidateOut(BaseModel):
    """A vehicle the search saw in an image given without a box (the fit's winner first)."""

    bbox: list[float] = Field(..., description="[x, y, w, h] in pixels: the projected vehicle")
    model: str
    azimuth_deg: float
    cost: float = Field(..., description="choice cost (work px, lower is better)")
    fitted: bool = Field(..., description="searched fully (else: a rough pose the search did not reach)")
    confidence: float | None = None


class TemplateViewOut(BaseModel):
    """The image fitted under one shared car template (engine.matching.template_views)."""

    pose: PoseOut
    chamfer_px: float | None = None
    confidence: float | None = None


class PaintOut(BaseModel):
    lab: list[float | None] = Field(..., description="CIELAB under D65 (L* 0-100, a*, b*)")
    name: str | None = Field(None, description="a plain colour name: white, silver, grey, black, red, blue, ...")


class FrontRearOut(BaseModel):
    """Which end of the vehicle the camera sees most and how sure the fit is of it."""

    view: Literal["front", "rear", "side"] = Field(
        ..., description="front: |azimuth| <= 60 deg, rear: >= 120, else side (engine.pose.front_rear)"
    )
    p: float | None = Field(
        None,
        ge=0.0,
        le=1.0,
        description="calibrated probability that the fit is not turned round (1.0 for a pose the caller gave)",
    )


class FitOut(BaseModel):
    """The contract's fit result."""

    model_config = ConfigDict(extra="allow")
    model: str
    model_scores: dict[str, float | None] = Field(
        ...,
        description="per template, the robust average closest-point distance in pixels of its best pose, "
        "weighted by how well one albedo x SH explains its body (lower is better; the chosen "
        "model has the lowest)",
    )
    pose: PoseOut
    intrinsics: IntrinsicsOut
    chamfer_px: float | None
    albedo: list[float | None] = Field(..., description="uniform body albedo per channel")
    paint: PaintOut | None = Field(
        None,
        description="the body colour a person sees: the body as photographed (its sunlit side, the "
        "clear coat's reflection taken off; white, silver, grey and black on a tone curve: "
        "engine.photometry.paint); albedo is on the light's free scale and is no colour to show",
    )
    sh: list[list[float]] = Field(..., description="per channel, 9 SH coefficients in contract order")
    spectrum: Spectrum
    bbox: list[float] | None = Field(None, description="[x, y, w, h] in pixels")
    timings_ms: dict[str, float]
    category: str | None = Field(None, description="the template's class (compact, sedan, pickup, suv, truck)")
    shape: ShapeOut | None = Field(None, description="the template's shape as fitted to this vehicle")
    confidence: float | None = Field(
        None,
        ge=0.0,
        le=1.0,
        description="how far the fit can be trusted: among fits of confidence c about a "
        "fraction c has the azimuth within 20 deg (1.0 for a pose the caller gave)",
    )
    front_rear: FrontRearOut | None = Field(None, description="the end seen and how sure the fit is of it")
    candidates: list[CandidateOut] = Field(
        default_factory=list,
        description="without a box: every distinct vehicle the search saw, the fitted one first "
        "(fit another one by giving its bbox); empty when a box was given",
    )
    template_views: dict[str, TemplateViewOut] = Field(
        default_factory=dict,
        description="match, recognize and enrollment: the image fitted under each car template "
        "(compact, sedan, suv, pickup), its pose searched for that template alone; "
        "empty for a pose the caller gave or with VMATCH_TEMPLATE_VIEWS=false",
    )


class FitPreviews(BaseModel):
    overlay: str = Field(..., description="URL of a PNG: template edges over the image")
    rerendered: str = Field(..., description="URL of a PNG: the fitted model rendered with the fitted lighting")


class FitResponse(FitOut):
    previews: FitPreviews


class MatchPreviews(BaseModel):
    relit: str = Field(..., description="URL of a PNG: reference relit in the target's pose and lighting")
    target_rerendered: str = Field(..., description="URL of a PNG: the target re-rendered from its own fit")
    reference_overlay: str | None = Field(None, description="URL of a PNG: fitted template edges on the reference")
    target_overlay: str | None = Field(None, description="URL of a PNG: fitted template edges on the target")
    residual: str | None = Field(
        None,
        description="URL of a PNG: the relit reference with each part coloured by "
        "how much the two differ there (blue none, red NMD 0.4 and more; "
        "the part that differs most outlined in white)",
    )


class MatchResponse(BaseModel):
    nmd: float | None = Field(
        ...,
        description="normalized matching distance (lower = more alike); "
        "null when the two views share too few pixels. With template "
        "views on both sides: blended with the mean over the car templates "
        "(shared_weight)",
    )
    own_template_nmd: float | None = Field(
        None,
        description="the NMD under the reference's own template (what "
        "the previews show; equals nmd without template views)",
    )
    template_views: bool = Field(False, description="true: both images were fitted under every car template too")
    shared_weight: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description=(
            "the weight of the distance averaged over the car templates in nmd (the rest is own_template_nmd): "
            "1 where both fits' templates were guesses (the runner-up template's score at most 10.5 % above the "
            "winner's, ln ratio 0.10), 0 where both were clear (16 % or more apart, ln ratio 0.15)"
        ),
    )
    decision: Decision = Field(
        ...,
        description="same / different vehicle, or unsure (the fits are uncertain or "
        "the NMD lies between the two thresholds)",
    )
    p_same: float = Field(
        ...,
        ge=0.0,
        le=1.0,
        description="calibrated probability that the two show one vehicle (for as many same as different pairs)",
    )
    evidence: EvidenceOut | None = Field(
        None,
        description="the full method's decision from all the evidence: each cue and its log-likelihood "
        "ratio (null: the paper's methods, or VMATCH_EVIDENCE=false, decide by the NMD calibration)",
    )
    calibration: CalibrationSummary | None = None
    residuals: Residuals | None = None
    method: str = "full"
    common_pixels: int = Field(0, description="pixels the comparison used (at the target's working crop)")
    reference: FitOut
    target: FitOut
    previews: MatchPreviews


class GalleryCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., min_length=1, max_length=200, pattern=r"\S", examples=["white VW Gol"])
    spectrum: Spectrum = "visible"


class GalleryOut(BaseModel):
    id: str
    name: str
    spectrum: Spectrum
    image_count: int
    created_at: datetime


class ImageOut(BaseModel):
    id: str
    gallery_id: str
    fit: FitOut
    filename: str
    width: int
    height: int
    created_at: datetime
    thumbnail: str = Field(..., description="URL of a small PNG of the enrolled image")


class EnrolledImage(BaseModel):
    id: str
    fit: FitOut


class RefusedImage(BaseModel):
    index: int = Field(..., description="the part's position among the request's images (from 0)")
    filename: str
    detail: str = Field(..., description="why it was refused, a sentence")


class EnrollResponse(BaseModel):
    images: list[EnrolledImage]
    refused: list[RefusedImage] = Field(
        default_factory=list,
        description="images of a mixed batch that were not images vmatch can read (the others were enrolled)",
    )


class JobAccepted(BaseModel):
    job: str = Field(..., description="id to poll at /v1/jobs/{id}")
    refused: list[RefusedImage] = Field(
        default_factory=list,
        description="images of the batch refused before the job started (unreadable); the job enrols the others",
    )


class JobOut(BaseModel):
    id: str
    kind: str
    state: JobState
    done: int
    total: int
    gallery_id: str | None = None
    result: dict | None = None
    error: str | None = None
    attempts: int = Field(
        0,
        description="how many times a runner took the job up (above 1: a queue worker "
        "stopped and another went on where the last commit ended)",
    )
    created_at: datetime
    updated_at: datetime


class RecognizeMatchPreviews(BaseModel):
    relit: str | None = Field(
        None,
        description="URL of a PNG: the enrolled image relit in the probe's "
        "pose and lighting (only for the top_k matches)",
    )


class RecognizeMatch(BaseModel):
    gallery_id: str
    gallery_name: str
    nmd: float | None = Field(..., description="best NMD over the gallery's images (null: nothing comparable)")
    image_id: str = Field(..., description="the enrolled image that gave the best NMD")
    # Order: best first. With the full method, by the gallery's fused evidence (p_same, the
    # log-odds in evidence); with the paper's methods or VMATCH_EVIDENCE=false, lowest NMD first.
    p_same: float | None = Field(
        None, ge=0.0, le=1.0, description="calibrated probability that the probe is this gallery's vehicle"
    )
    decision: Decision | None = None
    evidence: EvidenceOut | None = Field(
        None, description="the gallery's fused evidence (full method): its best views' cues and their LLRs"
    )
    previews: RecognizeMatchPreviews


class OpenSet(BaseModel):
    enrolled: bool = Field(
        ...,
        description="false: even the best gallery is not a confident match, so the "
        "probe's vehicle is answered 'not enrolled'",
    )
    decision: Decision = Field(..., description="the best gallery's decision (enrolled only when 'same')")
    p_same: float | None = None
    gallery_id: str | None = None
    gallery_name: str | None = None
    calibration: CalibrationSummary | None = None


class RetrievalInfo(BaseModel):
    two_stage: bool = Field(..., description="true: descriptor search, then NMD re-rank of the candidates")
    candidates: int = Field(..., description="enrolled images the index handed to the NMD re-rank")
    indexed: int = Field(..., description="enrolled images of the spectrum in the index")


class RecognizeResponse(BaseModel):
    probe: FitOut
    matches: list[RecognizeMatch]
    open_set: OpenSet | None = None
    method: str = "full"
    compared: int = Field(..., description="enrolled images the probe was compared with")
    retrieval: RetrievalInfo | None = Field(None, description="set when recognition was two-stage (at scale)")
    timings_ms: dict[str, float]


_ERROR_TEXT = {
    400: "bad input (unreadable image, bad bbox, ...)",
    401: "missing or wrong X-API-Key",
    404: "no such gallery, image, job or preview",
    409: "conflicts with what is stored (e.g. the gallery name is taken)",
    413: "request body too large",
    422: "the request's fields are invalid, or no vehicle was found in the image",
    503: "headless OpenGL is unavailable on this server",
}


def error_responses(*codes: int) -> dict[int, dict]:
    """OpenAPI entries for error answers, all ``{"detail": str}``."""
    return {c: {"model": ErrorOut, "description": _ERROR_TEXT[c]} for c in codes}
