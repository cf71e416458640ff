"""Database operations of the service; each public function is one transaction and commits it.

Routes call these and never commit themselves.
"""

from __future__ import annotations

import hashlib
import json
import time

from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from .schemas import MissionCreate
from .tables import Job, Mission, ModelVersion, PlanResult, TrainingRun

__all__ = [
    "IdempotencyConflict",
    "active_model",
    "create_training_run",
    "get_mission",
    "list_missions",
    "list_model_versions",
    "register_shipped_weights",
    "submit_mission",
]


class IdempotencyConflict(Exception):
    """An Idempotency-Key reused with a different request body."""


def _hash(request: MissionCreate) -> str:
    return hashlib.sha256(json.dumps(request.model_dump(mode="json"), sort_keys=True).encode()).hexdigest()


def submit_mission(session: Session, request: MissionCreate, key: str | None) -> tuple[Mission, bool]:
    """Store a mission and its planning job; with a known ``key``, the earlier mission instead.

    Returns ``(mission, created)``. Raises :class:`IdempotencyConflict` when ``key`` names a
    mission with a different request.
    """
    digest = _hash(request)
    if key is not None:
        existing = session.scalar(select(Mission).where(Mission.idempotency_key == key))
        if existing is not None:
            return _replay(existing, digest)
    mission = Mission(request=request.model_dump(mode="json"), request_hash=digest, idempotency_key=key)
    session.add(mission)
    try:
        session.flush()
        session.add(Job(kind="plan", mission_id=mission.id))
        session.commit()
    except IntegrityError:  # a concurrent request with the same key won the race
        session.rollback()
        return _replay(session.scalars(select(Mission).where(Mission.idempotency_key == key)).one(), digest)
    return mission, True


def _replay(mission: Mission, digest: str) -> tuple[Mission, bool]:
    if mission.request_hash != digest:
        raise IdempotencyConflict
    return mission, False


def get_mission(session: Session, mission_id: str) -> tuple[Mission, PlanResult | None] | None:
    """The mission and its plan (None while unfinished), or None when there is no such mission."""
    session.rollback()  # a fresh snapshot: see what workers committed since
    mission = session.get(Mission, mission_id)
    if mission is None:
        return None
    return mission, session.get(PlanResult, mission_id)


def list_missions(session: Session, skip: int, limit: int) -> tuple[list[tuple[Mission, PlanResult | None]], int]:
    """A page of missions, newest first, and the total count."""
    count = session.scalar(select(func.count()).select_from(Mission)) or 0
    rows = session.execute(
        select(Mission, PlanResult)
        .outerjoin(PlanResult, PlanResult.mission_id == Mission.id)
        .order_by(Mission.created_at.desc(), Mission.id)
        .offset(skip)
        .limit(limit)
    ).all()
    return [(m, p) for m, p in rows], count


def active_model(session: Session, kind: str = "router") -> ModelVersion | None:
    """The active model version of ``kind``, if any."""
    return session.scalar(select(ModelVersion).where(ModelVersion.kind == kind, ModelVersion.active.is_(True)))


def list_model_versions(session: Session) -> list[ModelVersion]:
    """Every model version, oldest first."""
    return list(session.scalars(select(ModelVersion).order_by(ModelVersion.id)))


def register_shipped_weights(session: Session, path) -> None:
    """Record the shipped router weights as the first, active version (once)."""
    if not path.exists() or session.scalar(select(ModelVersion).where(ModelVersion.name == "router-shipped")):
        return
    session.add(
        ModelVersion(kind="router", name="router-shipped", path=str(path), active=active_model(session) is None)
    )
    try:
        session.commit()
    except IntegrityError:  # another process registered it first
        session.rollback()


def create_training_run(session: Session, model: str, config: dict) -> TrainingRun:
    """A queued training run and its job."""
    run = TrainingRun(model=model, config=config, progress={})
    session.add(run)
    session.flush()
    session.add(Job(kind="train", training_run_id=run.id))
    session.commit()
    return run


def activate_if_better(session: Session, version: ModelVersion) -> bool:
    """Make ``version`` active if it validates at least as well as the active one; commits."""
    current = active_model(session, version.kind)
    better = (
        current is None or current.val_reward is None or (version.val_reward or float("-inf")) >= current.val_reward
    )
    if better:
        session.execute(update(ModelVersion).where(ModelVersion.kind == version.kind).values(active=False))
        version.active = True
    session.commit()
    return better


def now() -> float:
    return time.time()
