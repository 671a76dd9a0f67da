"""Tunnel matches keep their decision's evidence (``evidence``, JSON; issue 25).

engine.handover.evidence: timing residual and z, nats of timing, signatures and each stage-2
measurement, the cost of "no match" and the margin to the runner-up, so a wrong decision of
the stream can be traced. Matches stored before this revision keep NULL (their evidence was
never kept).

Revision ID: 0007_match_evidence
Revises: 0006_camera_start
Create Date: 2026-12-23 23:40:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007_match_evidence"
down_revision = "0006_camera_start"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("tunnel_matches", schema=None) as batch_op:
        batch_op.add_column(sa.Column("evidence", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("tunnel_matches", schema=None) as batch_op:
        batch_op.drop_column("evidence")
