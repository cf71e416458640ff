"""Jobs (the workers): claim one with a lease and a fencing token, renew, finish or fail it; lost and overdue work."""

from __future__ import annotations

import time
from dataclasses import dataclass

from sqlalchemy import and_, func, or_, select, update
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, aliased

from app.api.schemas import MissionCreate, MissionResult
from app.db.crud.common import claim_first, rowcount
from app.db.crud.missions import mission_request
from app.db.crud.models import active_model
from app.db.crud.webhooks import webhook_due
from app.db.orm import Job, Mission, ModelVersion, PlanResult, TrainingRun, WorkerBeat

__all__ = [
    "TRAINING_OWNER",
    "Claim",
    "PlanningJob",
    "claim_job",
    "fail_job",
    "finish_mission",
    "job_subject",
    "overdue_work",
    "renew_lease",
    "retire_lost_jobs",
    "start_planning",
]


# -- jobs (the workers) ------------------------------------------------------------------
@dataclass(frozen=True)
class Claim:
    """A job claimed by a worker: its id, the claim's fencing token, its kind and its attempt number."""

    job_id: int
    token: str
    kind: str
    attempts: int


#: ``jobs.owner`` of training jobs: a turn of their own in the fair claim order.
TRAINING_OWNER = "(training)"


def _claimable(now: float, max_lost: int | None = None):
    """Queued, or running with a lease that ran out, lost fewer than ``max_lost`` times (each claim
    of a job that is running again lost its lease: ``attempts`` claims, all lost)."""
    lost = and_(Job.status == "running", Job.lease_until < now)
    if max_lost is not None:
        lost = and_(lost, Job.attempts < max_lost)
    return or_(Job.status == "queued", lost)


def claim_job(
    session: Session,
    worker: str,
    lease_s: float,
    *,
    max_lost: int | None = None,
    max_running_work: float | None = None,
    max_work: float | None = None,
    now: float | None = None,
) -> Claim | None:
    """Claim the next job for ``worker``, with a lease of ``lease_s`` seconds and a fresh token;
    None when there is none or another worker won the race.

    The next job, fair over owners (clients; training runs are one more): among the claimable jobs
    (queued, or whose lease ran out fewer than ``max_lost`` times), that of the owner whose latest
    claim is the oldest (never claimed: first), the owner's oldest job first: a round robin over
    owners, so one client's backlog never waits another's out. A client whose running jobs hold
    ``max_running_work`` target-seconds or more (targets x budget) gets no further job until they
    end (one job always may run; missions of a service running open, owner ``""``, are not capped);
    concurrent workers may start one job each beyond that cap. With ``max_work`` (an express
    worker) only planning jobs of at most that many target-seconds are claimed.

    One transaction: ``SELECT ... FOR UPDATE OF jobs SKIP LOCKED`` (PostgreSQL: concurrent workers
    skip each other's rows), then an ``UPDATE ... WHERE`` on the same state, the atomic claim on
    SQLite. ``now`` (epoch seconds) is for tests.
    """
    now = time.time() if now is None else now
    other = aliased(Job)
    served = select(func.max(other.claimed_at)).where(other.owner == Job.owner).scalar_subquery()
    query = select(Job.id, Job.kind, Job.attempts).where(_claimable(now, max_lost))
    if max_running_work is not None:
        running = (
            select(func.coalesce(func.sum(other.work), 0.0))
            .where(other.owner == Job.owner, other.status == "running", other.lease_until >= now)
            .scalar_subquery()
        )
        query = query.where(or_(Job.owner == "", running == 0, running + Job.work <= max_running_work))
    if max_work is not None:
        query = query.where(Job.kind == "plan", Job.work <= max_work)
    query = query.order_by(func.coalesce(served, 0.0), Job.created_at, Job.id)
    values = {
        "status": "running",
        "worker": worker,
        "lease_until": now + lease_s,
        "heartbeat_at": now,
        "claimed_at": now,
        "deadline_at": None,
        "attempts": Job.attempts + 1,
    }
    claimed = claim_first(session, query, Job, _claimable(now, max_lost), values)
    if claimed is None:
        return None
    row, token = claimed
    return Claim(row.id, token, row.kind, row.attempts + 1)


def retire_lost_jobs(session: Session, max_lost: int, now: float | None = None) -> list[str]:
    """End failed every job whose lease ran out for the ``max_lost``-th time (its worker crashed, was
    killed or hung that often): its mission with ``error_code`` ``gave_up`` (its webhook due now), or
    its training run; they are never claimed again (:func:`claim_job` skips them). Returns the ids
    of the missions ended. ``now`` (epoch seconds) is for tests."""
    now = time.time() if now is None else now
    lost = and_(Job.status == "running", Job.lease_until < now, Job.attempts >= max_lost)
    try:
        rows = session.execute(
            select(Job.id, Job.claim_token, Job.attempts, Job.mission_id, Job.training_run_id)
            .where(lost)
            .limit(20)
            .with_for_update(skip_locked=True)
        ).all()
        ended: list[str] = []
        for row in rows:
            result = session.execute(
                update(Job).where(Job.id == row.id, Job.claim_token == row.claim_token, lost)
                .values(status="failed", lease_until=None)
            )  # fmt: skip
            if rowcount(result) != 1:
                continue
            error = f"gave up: its worker stopped (crashed, was killed or hung) in each of {row.attempts} attempts"
            if row.mission_id is not None:
                _end_mission_failed(session, row.mission_id, "gave_up", error, now)
                ended.append(row.mission_id)
            if row.training_run_id is not None:
                session.execute(
                    update(TrainingRun)
                    .where(TrainingRun.id == row.training_run_id)
                    .values(status="failed", error=error, finished_at=now)
                )
        session.commit()
    except OperationalError:  # SQLite: another writer got there first; the next call retires them
        session.rollback()
        return []
    return ended


def _end_mission_failed(session: Session, mission_id: str, code: str, error: str, now: float) -> None:
    """Mission ``mission_id`` failed (``error_code`` ``code``), its webhook due now (in the open transaction)."""
    session.execute(
        update(Mission)
        .where(Mission.id == mission_id)
        .values(status="failed", error=error, error_code=code, finished_at=now)
    )
    webhook_due(session, mission_id, now)


def overdue_work(session: Session, stale_s: float, now: float | None = None) -> tuple[int, int]:
    """``(overdue_jobs, overrunning)``: running jobs whose lease is alive past their ``deadline_at``,
    and the abandoned planner threads that workers with a heartbeat younger than ``stale_s`` report."""
    now = time.time() if now is None else now
    overdue = session.scalar(
        select(func.count())
        .select_from(Job)
        .where(Job.status == "running", Job.lease_until >= now, Job.deadline_at < now)
    )
    overrunning = session.scalar(
        select(func.coalesce(func.sum(WorkerBeat.overrunning), 0)).where(WorkerBeat.heartbeat_at >= now - stale_s)
    )
    return int(overdue or 0), int(overrunning or 0)


def renew_lease(session: Session, claim: Claim, lease_s: float) -> bool:
    """Renew the lease of ``claim``'s job by ``lease_s`` seconds; False once the job is no longer its."""
    now = time.time()
    result = session.execute(
        update(Job)
        .where(Job.id == claim.job_id, Job.claim_token == claim.token, Job.status == "running")
        .values(lease_until=now + lease_s, heartbeat_at=now)
    )
    session.commit()
    return rowcount(result) == 1


def job_subject(session: Session, job_id: int) -> str:
    """``mission <id>`` or ``training run <id>`` of a job, for the log (``?`` when it is gone)."""
    job = session.get(Job, job_id)
    if job is None:
        return "?"
    return f"mission {job.mission_id}" if job.mission_id is not None else f"training run {job.training_run_id}"


@dataclass(frozen=True)
class PlanningJob:
    """A planning job as it starts: its mission, the request, when it was created (epoch seconds)
    and the active model versions of that moment (None: no active version of that kind)."""

    mission_id: str
    request: MissionCreate
    created_at: float
    router: ModelVersion | None
    allocator: ModelVersion | None


def start_planning(
    session: Session, job_id: int, overrun_factor: float | None = None, overrun_slack_s: float = 0.0
) -> PlanningJob:
    """Mark the mission of planning job ``job_id`` running and read, once, what it plans with; with
    ``overrun_factor``, the job overruns (``deadline_at``) ``overrun_factor`` x its time budget +
    ``overrun_slack_s`` seconds from now."""
    job = session.get(Job, job_id)
    if job is None or job.mission_id is None:
        raise ValueError(f"job {job_id} is not a planning job.")
    mission = session.get(Mission, job.mission_id)
    if mission is None:
        raise ValueError(f"job {job_id}'s mission {job.mission_id} does not exist.")
    started = PlanningJob(
        mission.id, mission_request(mission), mission.created_at, active_model(session, "router"),
        active_model(session, "allocator"),
    )  # fmt: skip
    mission.status = "running"
    if overrun_factor is not None:
        job.deadline_at = time.time() + overrun_factor * started.request.time_budget_s + overrun_slack_s
    session.commit()
    return started


def end_job(session: Session, claim: Claim, status: str) -> bool:
    """End ``claim``'s job with ``status`` (in the open transaction); False when it is no longer its."""
    result = session.execute(
        update(Job)
        .where(Job.id == claim.job_id, Job.claim_token == claim.token)
        .values(status=status, lease_until=None)
    )
    return rowcount(result) == 1


def finish_mission(session: Session, claim: Claim, mission_id: str, result: MissionResult) -> bool:
    """Store ``result`` as mission ``mission_id``'s plan and end it and its job done, in one
    transaction; False (nothing written) when the job is no longer ``claim``'s."""
    if not end_job(session, claim, "done"):
        session.rollback()
        return False
    session.add(PlanResult(mission_id=mission_id, summary=result.model_dump(mode="json"), routes=result.routes))
    finished = time.time()
    session.execute(
        update(Mission)
        .where(Mission.id == mission_id)
        .values(status="done", finished_at=finished, model_version_id=result.model_version_id)
    )
    webhook_due(session, mission_id, finished)
    session.commit()
    return True


def fail_job(session: Session, claim: Claim, code: str, error: str) -> str | None:
    """End ``claim``'s job and its mission (``error_code`` ``code``) or training run as failed with the
    one-line ``error``, in one transaction. Returns the mission's id (None: a training run, or the job
    is no longer ``claim``'s and nothing was written)."""
    if not end_job(session, claim, "failed"):
        session.rollback()
        return None
    job = session.get(Job, claim.job_id)
    if job is None:
        session.rollback()
        return None
    mission_id, run_id = job.mission_id, job.training_run_id
    if mission_id is not None:
        _end_mission_failed(session, mission_id, code, error, time.time())
    if run_id is not None:
        session.execute(
            update(TrainingRun)
            .where(TrainingRun.id == run_id)
            .values(status="failed", error=error, finished_at=time.time())
        )
    session.commit()
    return mission_id
