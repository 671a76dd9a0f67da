"""``GET /v1/models``: the vehicle templates, as ``vmatch models`` prints them."""

from fastapi import APIRouter

from app.schemas import ModelOut
from engine.templates.registry import list_templates

router = APIRouter(prefix="/v1", tags=["models"])


@router.get("/models", response_model=list[ModelOut])
def models():
    """The vehicle templates: id, category, triangles and dimensions (length, width, height, m)."""
    return [t.describe() for t in list_templates()]
