"""Fit descriptors and compact fits for recognition at scale (engine.retrieval).

Images enrolled before this revision get their row from the service the first time it builds
its index (app.services.retrieval.backfill), from the stored ``Fit.dumps()``.

Revision ID: 0005_fit_descriptors
Revises: 0003
Create Date: 2026-12-17 14:40:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005_fit_descriptors"
down_revision = "0004_job_queue"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "fit_descriptors",
        sa.Column("seq", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("image_id", sa.String(length=32), nullable=False),
        sa.Column("spectrum", sa.String(length=16), nullable=False),
        sa.Column("model", sa.String(length=64), nullable=False),
        sa.Column("vector", sa.LargeBinary(), nullable=False),
        sa.Column("compact", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(
            ["image_id"], ["images.id"], name=op.f("fk_fit_descriptors_image_id_images"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("seq", name=op.f("pk_fit_descriptors")),
        sa.UniqueConstraint("image_id", name="uq_fit_descriptors_image_id"),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("fit_descriptors", schema=None) as batch_op:
        batch_op.create_index("ix_fit_descriptors_spectrum_seq", ["spectrum", "seq"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("fit_descriptors", schema=None) as batch_op:
        batch_op.drop_index("ix_fit_descriptors_spectrum_seq")
    op.drop_table("fit_descriptors")
