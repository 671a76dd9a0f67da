"""Tunnel cameras remember when they began reporting (``started_t``).

A downstream vehicle whose partner would have left the upstream camera before that camera's
first report has none to find (engine.handover.online, coverage). Cameras stored before this
revision keep NULL, which means "from the first detection", as before.

Revision ID: 0006_camera_start
Revises: 0005_fit_descriptors
Create Date: 2026-12-17 18:30:00
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0006_camera_start'
down_revision = '0005_fit_descriptors'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('tunnel_cameras', schema=None) as batch_op:
        batch_op.add_column(sa.Column('started_t', sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('tunnel_cameras', schema=None) as batch_op:
        batch_op.drop_column('started_t')
