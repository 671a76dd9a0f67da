"""Streaming handover: tunnels, their cameras, detections (events), camera-pair matcher states, final matches.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-17 12:36:29.745476
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "tunnels",
        sa.Column("id", sa.String(length=32), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("options", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_tunnels")),
    )
    op.create_table(
        "tunnel_cameras",
        sa.Column("tunnel_id", sa.String(length=32), nullable=False),
        sa.Column("camera", sa.String(length=100), nullable=False),
        sa.Column("position_m", sa.Float(), nullable=False),
        sa.Column("clock", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(
            ["tunnel_id"], ["tunnels.id"], name=op.f("fk_tunnel_cameras_tunnel_id_tunnels"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("tunnel_id", "camera", name=op.f("pk_tunnel_cameras")),
    )
    op.create_table(
        "tunnel_events",
        sa.Column("seq", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("tunnel_id", sa.String(length=32), nullable=False),
        sa.Column("camera", sa.String(length=100), nullable=False),
        sa.Column("label", sa.String(length=200), nullable=False),
        sa.Column("t", sa.Float(), nullable=False),
        sa.Column("speed_kmh", sa.Float(), nullable=True),
        sa.Column("signature", sa.LargeBinary(), nullable=False),
        sa.Column("sig_shape", sa.JSON(), nullable=False),
        sa.Column("extras", sa.JSON(), nullable=False),
        sa.Column("crop", sa.LargeBinary(), nullable=True),
        sa.Column("received_at", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["tunnel_id"], ["tunnels.id"], name=op.f("fk_tunnel_events_tunnel_id_tunnels"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("seq", name=op.f("pk_tunnel_events")),
        sa.UniqueConstraint("tunnel_id", "camera", "label", name="uq_tunnel_events_label"),
    )
    with op.batch_alter_table("tunnel_events", schema=None) as batch_op:
        batch_op.create_index("ix_tunnel_events_camera_t", ["tunnel_id", "camera", "t"], unique=False)

    op.create_table(
        "tunnel_matches",
        sa.Column("seq", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("tunnel_id", sa.String(length=32), nullable=False),
        sa.Column("up_camera", sa.String(length=100), nullable=False),
        sa.Column("up_label", sa.String(length=200), nullable=True),
        sa.Column("down_camera", sa.String(length=100), nullable=False),
        sa.Column("down_label", sa.String(length=200), nullable=False),
        sa.Column("t", sa.Float(), nullable=False),
        sa.Column("cost", sa.Float(), nullable=False),
        sa.Column("confidence", sa.Float(), nullable=False),
        sa.Column("score", sa.Float(), nullable=False),
        sa.Column("stage", sa.Integer(), nullable=False),
        sa.Column("window_end", sa.Float(), nullable=False),
        sa.Column("decided_at", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["tunnel_id"], ["tunnels.id"], name=op.f("fk_tunnel_matches_tunnel_id_tunnels"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("seq", name=op.f("pk_tunnel_matches")),
        sa.UniqueConstraint("tunnel_id", "down_camera", "down_label", name="uq_tunnel_matches_down"),
        sa.UniqueConstraint("tunnel_id", "up_camera", "up_label", name="uq_tunnel_matches_up"),
    )
    with op.batch_alter_table("tunnel_matches", schema=None) as batch_op:
        batch_op.create_index("ix_tunnel_matches_tunnel_seq", ["tunnel_id", "seq"], unique=False)

    op.create_table(
        "tunnel_pairs",
        sa.Column("tunnel_id", sa.String(length=32), nullable=False),
        sa.Column("upstream", sa.String(length=100), nullable=False),
        sa.Column("downstream", sa.String(length=100), nullable=False),
        sa.Column("state", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["tunnel_id"], ["tunnels.id"], name=op.f("fk_tunnel_pairs_tunnel_id_tunnels"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("tunnel_id", "upstream", name=op.f("pk_tunnel_pairs")),
    )


def downgrade() -> None:
    op.drop_table("tunnel_pairs")
    with op.batch_alter_table("tunnel_matches", schema=None) as batch_op:
        batch_op.drop_index("ix_tunnel_matches_tunnel_seq")

    op.drop_table("tunnel_matches")
    with op.batch_alter_table("tunnel_events", schema=None) as batch_op:
        batch_op.drop_index("ix_tunnel_events_camera_t")

    op.drop_table("tunnel_events")
    op.drop_table("tunnel_cameras")
    op.drop_table("tunnels")
