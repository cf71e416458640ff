"""Training runs: the held-out stored missions' scores of the new and the active version.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-16
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

_COLUMNS = ("holdout_missions", "holdout_objective", "baseline_holdout_objective")


def upgrade() -> None:
    with op.batch_alter_table("training_runs") as batch:
        batch.add_column(sa.Column("holdout_missions", sa.Integer))
        batch.add_column(sa.Column("holdout_objective", sa.Float))
        batch.add_column(sa.Column("baseline_holdout_objective", sa.Float))


def downgrade() -> None:
    with op.batch_alter_table("training_runs") as batch:
        for name in _COLUMNS:
            batch.drop_column(name)
