"""Clients and their missions, worker heartbeats, error codes.

``missions.owner`` is the client (API key name) that created a mission (null: the service ran
open); ``missions.error_code`` a short code beside the one-line ``error``; ``api_keys`` the client
keys added through the admin API (sha256 of the key, never the key); ``workers`` one row per live
worker with its heartbeat (``/readyz``).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("missions") as batch:
        batch.add_column(sa.Column("owner", sa.String(64)))
        batch.add_column(sa.Column("error_code", sa.String(32)))
    op.create_index("ix_missions_owner", "missions", ["owner"])
    op.create_table(
        "api_keys",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("name", sa.String(64), nullable=False, unique=True),
        sa.Column("key_sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("revoked_at", sa.Float),
    )
    op.create_table(
        "workers",
        sa.Column("name", sa.String(255), primary_key=True),
        sa.Column("started_at", sa.Float, nullable=False),
        sa.Column("heartbeat_at", sa.Float, nullable=False, index=True),
    )


def downgrade() -> None:
    op.drop_table("workers")
    op.drop_table("api_keys")
    op.drop_index("ix_missions_owner", "missions")
    with op.batch_alter_table("missions") as batch:
        batch.drop_column("error_code")
        batch.drop_column("owner")
