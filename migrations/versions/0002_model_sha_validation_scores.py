"""Model versions: sha256, validation set, one active per kind; training runs: the validation scores.

Revision ID: 0002
Revises: 0001
Create Date: 2026-01-02
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("model_versions") as batch:
        batch.add_column(sa.Column("sha256", sa.String(64)))
        batch.add_column(sa.Column("val_set", sa.String(64)))
    op.create_index("ix_model_versions_sha256", "model_versions", ["sha256"])
    op.create_index(
        "uq_model_versions_one_active",
        "model_versions",
        ["kind"],
        unique=True,
        sqlite_where=sa.text("active"),
        postgresql_where=sa.text("active"),
    )
    with op.batch_alter_table("training_runs") as batch:
        batch.add_column(sa.Column("val_set", sa.String(64)))
        batch.add_column(sa.Column("val_reward", sa.Float))
        batch.add_column(sa.Column("baseline_model_version_id", sa.Integer))
        batch.add_column(sa.Column("baseline_val_reward", sa.Float))
        batch.add_column(sa.Column("activated", sa.Boolean))


def downgrade() -> None:
    with op.batch_alter_table("training_runs") as batch:
        for column in ("activated", "baseline_val_reward", "baseline_model_version_id", "val_reward", "val_set"):
            batch.drop_column(column)
    op.drop_index("uq_model_versions_one_active", "model_versions")
    op.drop_index("ix_model_versions_sha256", "model_versions")
    with op.batch_alter_table("model_versions") as batch:
        batch.drop_column("val_set")
        batch.drop_column("sha256")
