"""What every resource's operations share: the row count of an UPDATE, the clock, the claim of one row."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any, cast

from sqlalchemy import ColumnElement, CursorResult, Result, Row, Select, update
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from app.db.orm import Job, WebhookDelivery, new_id

__all__ = ["claim_first", "now", "rowcount"]


def rowcount(result: Result) -> int:
    """Rows an UPDATE or DELETE matched (``Session.execute`` is typed to give a Result; for these
    statements it gives a CursorResult, which holds the count)."""
    return cast(CursorResult, result).rowcount


def now() -> float:
    """The database clock: seconds since the epoch (``time.time()``)."""
    return time.time()


def claim_first(
    session: Session,
    candidates: Select,
    table: type[Job] | type[WebhookDelivery],
    claimable: ColumnElement[bool],
    values: Mapping[str, Any],
    *,
    then: Callable[[int], None] | None = None,
) -> tuple[Row, str] | None:
    """Claim the first row of ``candidates`` (a SELECT of ``table``'s rows for which ``claimable``
    holds, with their ``id``, in claim order) under a fresh fencing token, in one transaction.

    1. Lock it: ``SELECT ... LIMIT 1 FOR UPDATE OF <table> SKIP LOCKED`` (PostgreSQL: concurrent
       workers skip each other's rows).
    2. ``UPDATE ... WHERE id = <its id> AND <claimable>``, setting ``values`` and ``claim_token``:
       the atomic claim on SQLite (a row another worker claimed meanwhile matches nothing).
    3. ``then(id)`` in the same transaction, then commit.

    Returns the selected row and the token; None, rolled back, when no row is claimable, another
    worker won the race, or another SQLite writer held the database.
    """
    try:
        row = session.execute(candidates.limit(1).with_for_update(skip_locked=True, of=table)).first()
        if row is None:
            session.rollback()
            return None
        token = new_id()
        result = session.execute(
            update(table).where(table.id == row.id, claimable).values({**values, "claim_token": token})
        )
        if rowcount(result) != 1:
            session.rollback()
            return None
        if then is not None:
            then(row.id)
        session.commit()
    except OperationalError:  # SQLite: another writer got there first; try again later
        session.rollback()
        return None
    return row, token
