"""``GET /healthz``: liveness plus the GL renderer the engine draws with."""

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from app.core.config import VERSION
from app.schemas import HealthOut, error_responses
from engine.core.errors import RendererUnavailable
from engine.render.renderer import get_renderer

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=HealthOut, responses=error_responses(503))
def healthz():
    """Liveness: ``status``, the OpenGL renderer in use and the version; 503 when headless
    OpenGL is unavailable (nothing can be fitted)."""
    try:
        renderer = get_renderer().gl_renderer
    except RendererUnavailable as exc:
        return JSONResponse({"detail": f"Headless OpenGL is unavailable: {exc}"}, status_code=503)
    return {"status": "ok", "renderer": renderer, "version": VERSION}
