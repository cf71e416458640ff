"""Replanning and webhooks: ``missions.parent_id`` and ``missions.callback``.

``parent_id`` is the mission a ``POST /missions/{id}/replan`` started from (null otherwise);
``callback`` the state of the mission's webhook delivery (JSON: state, attempts, last_status,
delivered_at, last_error; null without a callback_url).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-16
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("missions") as batch:
        batch.add_column(sa.Column("parent_id", sa.String(32)))
        batch.add_column(sa.Column("callback", sa.JSON))
    op.create_index("ix_missions_parent_id", "missions", ["parent_id"])


def downgrade() -> None:
    op.drop_index("ix_missions_parent_id", "missions")
    with op.batch_alter_table("missions") as batch:
        batch.drop_column("callback")
        batch.drop_column("parent_id")
