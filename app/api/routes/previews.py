"""``GET /previews/{name}.png``: PNGs written by fit, match and recognize."""

from fastapi import APIRouter
from fastapi.responses import FileResponse

from app.api.deps import ServicesDep
from app.schemas import error_responses

router = APIRouter(tags=["previews"])


@router.get(
    "/previews/{name}.png",
    response_class=FileResponse,
    responses={200: {"content": {"image/png": {}}, "description": "the preview PNG"}, **error_responses(404)},
)
def preview(name: str, services: ServicesDep):
    # PreviewStore.path refuses any name outside its strict pattern (no '/', '..', ...).
    """A preview PNG written by fit, match or recognize (their answers give the URLs)."""
    return FileResponse(
        services.previews.path(name), media_type="image/png", headers={"Cache-Control": "private, max-age=3600"}
    )
