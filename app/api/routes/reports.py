"""Evaluation reports: ``GET /v1/reports`` lists report folders, ``GET /reports/{name}/...``
serves their files (index.html, PNG plots, results.json) read-only.

The reports directory is ``app.state.reports_dir`` when the app sets one, else the settings'
``reports_dir`` when present, else those of ``get_settings()`` (``VMATCH_REPORTS_DIR``, default
``./reports``) — the folder
``vmatch evaluate recognition|handover`` writes into by default. A report is a sub-folder
holding ``index.html``, ``table.html`` or ``results.json``. Paths are checked component by
component (letters, digits, ``._-``, no leading dot) and must resolve inside the report
folder, so ``..``, hidden files and symlinks out of it answer 404.
"""

from __future__ import annotations

import json
import re
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import FileResponse, RedirectResponse
from pydantic import BaseModel

router = APIRouter(tags=["reports"])

_COMPONENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
_MEDIA = {
    ".html": "text/html; charset=utf-8",
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".svg": "image/svg+xml",
    ".json": "application/json",
    ".md": "text/markdown; charset=utf-8",
    ".csv": "text/csv; charset=utf-8",
    ".txt": "text/plain; charset=utf-8",
}
_PAGES = ("index.html", "table.html")
# Report pages are static: no scripts, images and styles from the report itself only.
_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-cache",
    "Content-Security-Policy": "default-src 'none'; img-src 'self'; style-src 'unsafe-inline'",
}


class ReportOut(BaseModel):
    name: str
    experiment: str | None
    url: str
    modified_at: str
    files: int
    methods: list[str]
    plots: list[str] = []  # the report's PNG plots (top level, not thumbnails), as URLs


def get_reports_dir(request: Request) -> Path:
    state = request.app.state
    explicit = getattr(state, "reports_dir", None)
    if explicit is not None:
        return Path(explicit)
    services = getattr(state, "services", None)
    configured = getattr(getattr(services, "settings", None), "reports_dir", None)
    if configured is not None:
        return Path(configured)
    from app.core.config import get_settings

    return Path(get_settings().reports_dir)


ReportsDir = Annotated[Path, Depends(get_reports_dir)]


def _not_found(what: str) -> HTTPException:
    return HTTPException(status_code=404, detail=f"{what} was not found")


def _report_folder(root: Path, name: str) -> Path:
    if not _COMPONENT.match(name):
        raise _not_found(f"report {name[:60]!r}")
    folder = root / name
    if not folder.is_dir() or not any((folder / f).is_file() for f in (*_PAGES, "results.json")):
        raise _not_found(f"report {name!r}")
    return folder


def _experiment(folder: Path) -> tuple[str | None, list[str]]:
    try:
        data = json.loads((folder / "results.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None, []
    methods = list(data.get("methods", {})) if isinstance(data.get("methods"), dict) else []
    kind = data.get("experiment")
    if kind is None and methods:
        first = next(iter(data["methods"].values()), {})
        kind = "recognition" if "rank1_by_gallery_size" in first else "handover" if "accuracy" in first else None
    return kind, methods


@router.get("/v1/reports", response_model=list[ReportOut])
def list_reports(root: ReportsDir):
    """Every report folder under the reports directory, newest first."""
    if not root.is_dir():
        return []
    out = []
    for folder in root.iterdir():
        if not folder.is_dir() or not _COMPONENT.match(folder.name):
            continue
        if not any((folder / f).is_file() for f in (*_PAGES, "results.json")):
            continue
        kind, methods = _experiment(folder)
        mtime = max(p.stat().st_mtime for p in folder.iterdir())
        out.append(
            ReportOut(
                name=folder.name,
                experiment=kind,
                url=f"/reports/{folder.name}/",
                modified_at=datetime.fromtimestamp(mtime, UTC).isoformat(timespec="seconds"),
                files=sum(1 for p in folder.rglob("*") if p.is_file()),
                methods=methods,
                plots=[
                    f"/reports/{folder.name}/{p.name}" for p in sorted(folder.glob("*.png")) if _COMPONENT.match(p.name)
                ],
            )
        )
    out.sort(key=lambda r: r.modified_at, reverse=True)
    return out


@router.get("/reports/{name}", include_in_schema=False)
def report_root(name: str, root: ReportsDir):
    """Redirect to the report's page (``/reports/{name}/``, which links its plots relatively)."""
    _report_folder(root, name)
    # The page links its plots relatively: it must be served from a URL ending in '/'.
    return RedirectResponse(f"/reports/{name}/", status_code=307)


@router.get("/reports/{name}/", response_class=FileResponse, responses={404: {"description": "no such report"}})
def report_page(name: str, root: ReportsDir):
    """The report's page (index.html, or table.html)."""
    folder = _report_folder(root, name)
    for page in _PAGES:
        if (folder / page).is_file():
            return FileResponse(folder / page, media_type=_MEDIA[".html"], headers=_HEADERS)
    raise _not_found(f"a page of report {name!r}")


@router.get(
    "/reports/{name}/{path:path}",
    response_class=FileResponse,
    responses={404: {"description": "no such file in the report"}},
)
def report_file(name: str, path: str, root: ReportsDir):
    """One file of a report folder (plots, results.json, thumbnails)."""
    folder = _report_folder(root, name)
    parts = [p for p in path.split("/") if p != ""]
    if not parts or not all(_COMPONENT.match(p) and ".." not in p for p in parts):
        raise _not_found(f"file {path[:80]!r} of report {name!r}")
    target = folder.joinpath(*parts)
    media = _MEDIA.get(target.suffix.lower())
    try:
        real = target.resolve(strict=True)
        inside = real.is_relative_to(folder.resolve(strict=True))
    except (OSError, RuntimeError):
        inside = False
    if media is None or not inside or not real.is_file():
        raise _not_found(f"file {path[:80]!r} of report {name!r}")
    return FileResponse(real, media_type=media, headers=_HEADERS)
