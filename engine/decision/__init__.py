"""Answers a user can act on: NMD and the two fits' confidence turned into a calibrated
``p_same`` and a decision ``same`` / ``different`` / ``unsure`` (``calibration``), and the
per-part residual that explains it (``residuals``: body, roof, bonnet/boot, sides).

Layer 4: above matching (it reads fits and match results), below evaluation (which measures
and makes calibrations). Nothing here changes a fit or an NMD, so the fit cache's version tag
leaves this package out (engine.evaluation.fit_cache.engine_version_tag).
"""

from .calibration import (
    DECISIONS,
    Calibration,
    MethodCalibration,
    default_calibration,
    fit_method_calibration,
    load_calibration,
    parse_calibration,
)

__all__ = [
    "DECISIONS",
    "Calibration",
    "MethodCalibration",
    "default_calibration",
    "fit_method_calibration",
    "load_calibration",
    "parse_calibration",
]
