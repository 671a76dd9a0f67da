"""``/v1/calibrations``: the calibration that turns NMD into ``p_same`` and a decision, per spectrum.

``GET`` shows the ones in force (and where each came from); ``PUT /v1/calibrations/{spectrum}``
puts a calibration made by ``vmatch evaluate verification --save-calibration`` in force (stored,
so it survives a restart); ``DELETE`` goes back to ``VMATCH_CALIBRATION_FILE`` or the packaged
default. A malformed calibration, or one made for the other spectrum, answers 400 with a
sentence and the calibration in force stays.
"""

from typing import Annotated

from fastapi import APIRouter, Path

from app.api.deps import ApiKeyDep, ServicesDep
from app.schemas import CalibrationIn, CalibrationOut, CalibrationsOut, Spectrum, error_responses

router = APIRouter(prefix="/v1/calibrations", tags=["calibrations"])
SpectrumPath = Annotated[Spectrum, Path(description="visible or nir: the two calibrate apart")]


@router.get("", response_model=CalibrationsOut)
def list_calibrations(services: ServicesDep):
    """The calibration in force for each spectrum (visible, nir): uploaded or packaged, with
    the calibration files refused at start (``problems``)."""
    store = services.calibrations
    return {
        "visible": store.active("visible").to_json(),
        "nir": store.active("nir").to_json(),
        "problems": list(store.problems),
    }


@router.get("/{spectrum}", response_model=CalibrationOut, responses=error_responses(422))
def get_calibration(spectrum: SpectrumPath, services: ServicesDep):
    """The calibration in force for one spectrum (``visible`` or ``nir``): uploaded or packaged."""
    return services.calibrations.active(spectrum).to_json()


@router.put(
    "/{spectrum}", response_model=CalibrationOut, dependencies=[ApiKeyDep], responses=error_responses(400, 401, 422)
)
def put_calibration(spectrum: SpectrumPath, body: CalibrationIn, services: ServicesDep):
    """Upload the calibration of one spectrum (the JSON ``vmatch evaluate verification
    --save-calibration`` writes): in force at once and after a restart."""
    record = body.model_dump(exclude_none=True)
    return services.calibrations.put(spectrum, record).to_json()


@router.delete(
    "/{spectrum}", response_model=CalibrationOut, dependencies=[ApiKeyDep], responses=error_responses(401, 422)
)
def reset_calibration(spectrum: SpectrumPath, services: ServicesDep):
    """Drop the uploaded calibration of one spectrum; the packaged one, in force again, is returned."""
    return services.calibrations.reset(spectrum).to_json()
