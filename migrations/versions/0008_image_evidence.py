"""Enrolled images keep their fit's evidence (``images.evidence``, bytes; issue 26).

engine.evidence.store: the paint, shape and detail descriptors the fused decision reads,
computed once at enrolment, so ranking 1,000 enrolled images costs arithmetic, not a few
hundred milliseconds an image. Images enrolled before this revision keep NULL and compute
their evidence from their full fit when first ranked.

Revision ID: 0008_image_evidence
Revises: 0007_match_evidence
Create Date: 2026-12-24 02:20:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0008_image_evidence"
down_revision = "0007_match_evidence"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("images", schema=None) as batch_op:
        batch_op.add_column(sa.Column("evidence", sa.LargeBinary(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("images", schema=None) as batch_op:
        batch_op.drop_column("evidence")
