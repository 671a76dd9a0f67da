"""Distributed jobs: the owning backend, a worker's lease and attempts on jobs; the job and
input position that wrote an image (unique, so a retried job cannot enrol an input twice).

Revision ID: 0004_job_queue
Revises: 0003
Create Date: 2026-12-17 14:40:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004_job_queue"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("backend", sa.String(length=16), server_default="thread", nullable=False))
        batch_op.add_column(sa.Column("worker", sa.String(length=200), nullable=True))
        batch_op.add_column(sa.Column("lease_until", sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column("attempts", sa.Integer(), server_default="0", nullable=False))
    with op.batch_alter_table("images", schema=None) as batch_op:
        batch_op.add_column(sa.Column("job_id", sa.String(length=32), nullable=True))
        batch_op.add_column(sa.Column("job_position", sa.Integer(), nullable=True))
        batch_op.create_unique_constraint("uq_images_job_position", ["job_id", "job_position"])


def downgrade() -> None:
    with op.batch_alter_table("images", schema=None) as batch_op:
        batch_op.drop_constraint("uq_images_job_position", type_="unique")
        batch_op.drop_column("job_position")
        batch_op.drop_column("job_id")
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_column("attempts")
        batch_op.drop_column("lease_until")
        batch_op.drop_column("worker")
        batch_op.drop_column("backend")
