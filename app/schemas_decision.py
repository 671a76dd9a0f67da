"""Models of decisions in the HTTP API: the calibrations, the evidence behind a decision and
the per-part residuals (re-exported by app.schemas, where every request and response model
can be imported from)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Spectrum = Literal["visible", "nir"]
Decision = Literal["same", "different", "unsure"]


class CalibrationSummary(BaseModel):
    model_config = ConfigDict(extra="allow")
    spectrum: Spectrum
    created_at: str = Field(..., description="when the calibration was made (ISO 8601, UTC)")
    thresholds: dict[str, float] = Field(
        ..., description="p_same at or above 'same' is same, at or below 'different' is different, unsure between"
    )
    data: str | None = Field(None, description="the galleries folder the calibration was made on")


class RegionResidual(BaseModel):
    value: float | None = Field(
        ...,
        description="the NMD the pair would have if the whole vehicle differed as "
        "this region does (null: too few shared pixels)",
    )
    pixels: int = Field(..., description="shared pixels in the region (at the target's working crop)")
    share: float = Field(..., description="the region's share of the squared distance")


class Residuals(BaseModel):
    regions: dict[str, RegionResidual] = Field(
        ..., description="body, roof, bonnet_boot, sides, ends (front and rear faces), glass_wheels_lights"
    )
    most_different: str | None = Field(None, description="the region (other than body as a whole) that differs most")


class CueOut(BaseModel):
    value: float | None = Field(
        None,
        description="the cue's value: nmd the NMD, colour the ΔE2000 between the two paints, shape and "
        "detail their descriptor distances (null: not known for this pair)",
    )
    llr: float | None = Field(None, description="what the cue added to the log-odds of 'same' (0: nothing)")


class EvidenceOut(BaseModel):
    cues: dict[str, CueOut] = Field(..., description="each cue of the evidence model (engine.evidence)")
    model: dict = Field(..., description="the evidence model that decided: format, spectrum, cues, thresholds, data")
    nmd_only: dict | None = Field(None, description="p_same and decision of the NMD calibration alone")
    log_odds: float | None = Field(None, description="the gallery's fused log-odds of 'same' (recognition)")


class CalibrationIn(BaseModel):
    """A calibration as ``vmatch evaluate verification --save-calibration`` writes it."""

    model_config = ConfigDict(extra="allow")
    spectrum: Spectrum
    methods: dict[str, dict] = Field(
        ...,
        description="per method {'a', 'b', 'gamma', 'prior'}: "
        "p_same = w sigmoid(a + b ln nmd) + (1 - w) prior, "
        "w = (confidence_ref confidence_target)^gamma",
    )
    thresholds: dict[str, float] | None = Field(None, description="{'same': p, 'different': p}")
    created_at: str | None = None
    source: dict | None = Field(None, description="the data it was made on")


class CalibrationOut(BaseModel):
    origin: str = Field(..., description="'uploaded', 'file <path>' (VMATCH_CALIBRATION_FILE) or 'default'")
    calibration: dict = Field(..., description="the calibration record (format vmatch-calibration-1)")


class CalibrationsOut(BaseModel):
    visible: CalibrationOut
    nir: CalibrationOut
    problems: list[str] = Field(default_factory=list, description="calibration files refused at start")
