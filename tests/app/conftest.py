"""Fixtures for the service tests: settings on a temporary data folder, a database URL (SQLite,
plus PostgreSQL when ``VMATCH_TEST_POSTGRES_URL`` is set), a TestClient, and synthetic vehicle
images with known model and pose (so fits can skip the pose search where a test is not about it).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

POSTGRES_URL = os.environ.get("VMATCH_TEST_POSTGRES_URL", "").strip()


def reset_postgres(url: str) -> None:
    """Drop everything in the test database's public schema (each test starts empty)."""
    from sqlalchemy import create_engine, text

    eng = create_engine(url)
    with eng.begin() as conn:
        conn.execute(text("DROP SCHEMA IF EXISTS public CASCADE"))
        conn.execute(text("CREATE SCHEMA public"))
    eng.dispose()


# The PostgreSQL variant of every storage/API test exists only when a server is configured
# (tests/app/db/test_migrations.py::test_postgres_is_configured says so when it is not).
_BACKENDS = ["sqlite"] + ([pytest.param("postgres", marks=pytest.mark.postgres)] if POSTGRES_URL else [])


@pytest.fixture(params=_BACKENDS)
def database_url(request, tmp_path) -> str:
    """An empty database: SQLite in tmp_path, or the PostgreSQL test database (reset)."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'db' / 'vmatch.db'}"
    reset_postgres(POSTGRES_URL)
    return POSTGRES_URL


@pytest.fixture
def settings_factory(tmp_path, database_url):
    from app.core.config import Settings

    def make(**overrides):
        values = {"data_dir": tmp_path / "data", "database_url": database_url, "api_key": None, "job_workers": 1}
        values.update(overrides)
        return Settings(**values)

    return make


@pytest.fixture
def settings(settings_factory):
    return settings_factory()


@pytest.fixture
def client_factory(settings_factory):
    """Build TestClients with chosen settings; all are closed (lifespan ended) at teardown."""
    from fastapi.testclient import TestClient

    from app.main import create_app

    opened = []

    def make(**overrides):
        c = TestClient(create_app(settings_factory(**overrides)))
        c.__enter__()
        opened.append(c)
        return c

    yield make
    for c in reversed(opened):
        c.__exit__(None, None, None)


@pytest.fixture
def client(client_factory):
    return client_factory()


# ----------------------------------------------------------------------------- synthetic images


@dataclass
class Shot:
    """One synthetic photo: PNG bytes, the model and pose that drew it (JSON text)."""

    png: bytes
    model: str
    pose_json: str
    image: np.ndarray

    def part(self, name: str = "image", filename: str = "shot.png"):
        return (name, (filename, self.png, "image/png"))


def render_shot(
    model: str = "sedan",
    azimuth: float = 35.0,
    elevation: float = 12.0,
    distance: float = 9.0,
    albedo=(0.7, 0.12, 0.1),
    light=(0.3, -0.6, -0.7),
    size=(256, 192),
    spectrum: str = "visible",
    background: str = "gradient",
    noise: float = 0.01,
    seed: int = 0,
) -> Shot:
    from engine.core.camera import Intrinsics, look_at
    from engine.core.imageio import encode_png
    from engine.core.sh import sh_from_light
    from engine.sim.synth import render_image
    from engine.templates.registry import get_template

    t = get_template(model)
    K = Intrinsics.default(*size)
    h = t.dimensions_m[2]
    pose = look_at(azimuth, elevation, distance, target=(0.0, 0.0, h / 2))
    C = 3 if spectrum == "visible" else 1
    alb = np.asarray(albedo, float) if C == 3 else np.array([float(np.mean(albedo))])
    sh = sh_from_light(np.asarray(light, float), [1.0] * C, [0.3] * C)
    img = render_image(t, pose, K, alb, sh, background=background, noise_std=noise, seed=seed).image
    pose_json = json.dumps({"R": pose.R.tolist(), "t": pose.t.tolist()})
    return Shot(encode_png(img), model, pose_json, img)


@pytest.fixture(scope="session")
def shot() -> Shot:
    return render_shot()


@pytest.fixture(scope="session")
def shot2() -> Shot:
    return render_shot(azimuth=60.0, elevation=15.0, light=(-0.4, -0.5, -0.75), seed=1)


def known_pose_fields(s: Shot, prefix: str = "") -> dict:
    """Form fields that make the service skip the pose search for this shot."""
    return {f"{prefix}model": s.model, f"{prefix}pose": s.pose_json}


ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
