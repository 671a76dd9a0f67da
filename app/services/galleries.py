"""Galleries and enrolled images: create, list, read, delete (no engine work here)."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, undefer

from app.db.models import Gallery, Image
from app.services.errors import ConflictError
from app.services.fit_cache import FitCache
from engine.core.errors import NotFoundError


def gallery_record(g: Gallery, image_count: int) -> dict:
    return {"id": g.id, "name": g.name, "spectrum": g.spectrum, "image_count": image_count, "created_at": g.created_at}


def image_record(img: Image) -> dict:
    return {
        "id": img.id,
        "gallery_id": img.gallery_id,
        "fit": img.fit_json,
        "filename": img.filename,
        "width": img.width,
        "height": img.height,
        "created_at": img.created_at,
        "thumbnail": f"/v1/images/{img.id}/thumbnail.png",
    }


def _count(session: Session, gallery_id: str) -> int:
    return session.scalar(select(func.count(Image.id)).where(Image.gallery_id == gallery_id)) or 0


def create_gallery(session: Session, name: str, spectrum: str) -> dict:
    name = name.strip()
    if session.scalar(select(Gallery.id).where(Gallery.name == name)) is not None:
        raise ConflictError(f"a gallery named {name!r} already exists")
    g = Gallery(name=name, spectrum=spectrum)
    session.add(g)
    try:
        session.commit()
    except IntegrityError:  # created by a concurrent request between the check and the commit
        session.rollback()
        raise ConflictError(f"a gallery named {name!r} already exists") from None
    return gallery_record(g, 0)


def get_gallery(session: Session, gallery_id: str) -> Gallery:
    g = session.get(Gallery, gallery_id)
    if g is None:
        raise NotFoundError(f"gallery {gallery_id!r} does not exist")
    return g


def gallery_out(session: Session, gallery_id: str) -> dict:
    g = get_gallery(session, gallery_id)
    return gallery_record(g, _count(session, g.id))


def list_galleries(session: Session) -> list[dict]:
    counts = dict(session.execute(select(Image.gallery_id, func.count(Image.id)).group_by(Image.gallery_id)).all())
    rows = session.scalars(select(Gallery).order_by(Gallery.created_at, Gallery.name)).all()
    return [gallery_record(g, counts.get(g.id, 0)) for g in rows]


def delete_gallery(session: Session, gallery_id: str, cache: FitCache) -> None:
    g = get_gallery(session, gallery_id)
    ids = session.scalars(select(Image.id).where(Image.gallery_id == g.id)).all()
    session.delete(g)
    session.commit()
    cache.evict(ids)


def list_images(session: Session, gallery_id: str) -> list[dict]:
    get_gallery(session, gallery_id)
    rows = session.scalars(
        select(Image).where(Image.gallery_id == gallery_id).order_by(Image.created_at, Image.id)
    ).all()
    return [image_record(i) for i in rows]


def get_image(session: Session, image_id: str, *, with_bytes: str | None = None) -> Image:
    """An enrolled image; ``with_bytes`` = 'thumbnail' or 'original' loads that column too."""
    q = select(Image).where(Image.id == image_id)
    if with_bytes:
        q = q.options(undefer(getattr(Image, with_bytes)))
    img = session.scalars(q).first()
    if img is None:
        raise NotFoundError(f"image {image_id!r} does not exist")
    return img


def delete_image(session: Session, image_id: str, cache: FitCache) -> None:
    img = get_image(session, image_id)
    session.delete(img)
    session.commit()
    cache.evict([image_id])
