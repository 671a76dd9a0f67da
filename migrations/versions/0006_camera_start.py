"""Tunnel cameras remember when they began reporting (``started_t``).

A downstream vehicle whose partner would have left the upstream camera before that camera's
first report has none to find (engine.handover.online, coverage). Cameras stored before this
revision get the time of their first stored detection (NULL without one: the first detection
to come stands for the start).

Revision ID: 0006_camera_start
Revises: 0005_fit_descriptors
Create Date: 2026-12-17 18:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006_camera_start"
down_revision = "0005_fit_descriptors"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("tunnel_cameras", schema=None) as batch_op:
        batch_op.add_column(sa.Column("started_t", sa.Float(), nullable=True))
    op.execute(
        "UPDATE tunnel_cameras SET started_t = (SELECT MIN(e.t) FROM tunnel_events e "
        "WHERE e.tunnel_id = tunnel_cameras.tunnel_id AND e.camera = tunnel_cameras.camera)"
    )


def downgrade() -> None:
    with op.batch_alter_table("tunnel_cameras", schema=None) as batch_op:
        batch_op.drop_column("started_t")
