"""Fair claims, poison jobs and durable webhooks.

* ``jobs.owner`` (the client of the job's mission; ``""`` without one), ``jobs.work`` (targets x
  time budget, target-seconds), ``jobs.claimed_at`` (epoch seconds of the latest claim) and
  ``jobs.deadline_at`` (the moment a running job is past WORK_OVERRUN_FACTOR x its budget +
  WORK_OVERRUN_SLACK_S): the claim order interleaves owners and caps one owner's running work;
* ``workers.overrunning``: planner threads a worker gave up on that still run (``/readyz``);
* ``webhook_deliveries``: one row per mission with a ``callback_url`` (attempts, next try, last
  status and error, a claim lease), driven by the workers so that a restart resumes it. Pending
  deliveries of missions stored before this revision get their row here.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17
"""

from __future__ import annotations

import time

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("owner", sa.String(64), nullable=False, server_default=""))
        batch.add_column(sa.Column("work", sa.Float, nullable=False, server_default="0"))
        batch.add_column(sa.Column("claimed_at", sa.Float))
        batch.add_column(sa.Column("deadline_at", sa.Float))
    op.create_index("ix_jobs_owner_claimed_at", "jobs", ["owner", "claimed_at"])
    with op.batch_alter_table("workers") as batch:
        batch.add_column(sa.Column("overrunning", sa.Integer, nullable=False, server_default="0"))
    op.create_table(
        "webhook_deliveries",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("mission_id", sa.String(32), sa.ForeignKey("missions.id", ondelete="CASCADE"), nullable=False),
        sa.Column("url", sa.Text, nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("attempts", sa.Integer, nullable=False, server_default="0"),
        sa.Column("next_at", sa.Float),
        sa.Column("last_status", sa.Integer),
        sa.Column("last_error", sa.Text),
        sa.Column("delivered_at", sa.Float),
        sa.Column("claim_token", sa.String(32)),
        sa.Column("lease_until", sa.Float),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.UniqueConstraint("mission_id", name="uq_webhook_deliveries_mission_id"),
    )
    op.create_index("ix_webhook_deliveries_state_next_at", "webhook_deliveries", ["state", "next_at"])
    _backfill()


def _backfill() -> None:
    """Job owners from their missions; a delivery row for every mission whose webhook is pending
    (due now if the mission has finished, else once it does)."""
    bind = op.get_bind()
    bind.execute(
        sa.text(
            "UPDATE jobs SET owner = COALESCE((SELECT missions.owner FROM missions "
            "WHERE missions.id = jobs.mission_id), '') WHERE mission_id IS NOT NULL"
        )
    )
    missions = sa.table(
        "missions", sa.column("id"), sa.column("status"), sa.column("request", sa.JSON), sa.column("callback", sa.JSON)
    )
    deliveries = sa.table(
        "webhook_deliveries",
        sa.column("mission_id"),
        sa.column("url"),
        sa.column("state"),
        sa.column("attempts"),
        sa.column("next_at"),
        sa.column("created_at"),
    )
    now = time.time()
    rows = []
    for mission_id, status, request, callback in bind.execute(
        sa.select(missions.c.id, missions.c.status, missions.c.request, missions.c.callback).where(
            missions.c.callback.is_not(None)
        )
    ):
        url = (request or {}).get("callback_url")
        if not url or (callback or {}).get("state") != "pending":
            continue
        due = now if status in ("done", "failed") else None
        rows.append(
            {"mission_id": mission_id, "url": url, "state": "pending", "attempts": int(callback.get("attempts") or 0),
             "next_at": due, "created_at": now}
        )  # fmt: skip
    if rows:
        op.bulk_insert(deliveries, rows)


def downgrade() -> None:
    op.drop_index("ix_webhook_deliveries_state_next_at", "webhook_deliveries")
    op.drop_table("webhook_deliveries")
    with op.batch_alter_table("workers") as batch:
        batch.drop_column("overrunning")
    op.drop_index("ix_jobs_owner_claimed_at", "jobs")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("deadline_at")
        batch.drop_column("claimed_at")
        batch.drop_column("work")
        batch.drop_column("owner")
