"""Poison jobs and overrunning plans: a job that lost its lease MAX_ATTEMPTS times fails gave_up and
is never claimed again; a plan far past its budget is failed and its worker moves on; /readyz says
when a worker holds a job far past its budget. SQLite and PostgreSQL each."""

from __future__ import annotations

import threading
import time

import pytest
from conftest_service import make_settings
from fastapi.testclient import TestClient
from service_jobs import mission_of_job, sessions_fixture, submit  # noqa: F401 -- a fixture
from sqlalchemy import select, update

from app.db import crud
from app.db.orm import Job
from app.main import create_app
from app.service import worker as worker_module
from app.service.worker import Worker


def wait_for(condition, timeout: float = 20.0, what: str = "the condition"):
    """Poll ``condition()`` until it is truthy (its value), failing after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not (value := condition()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)
    return value


def mission(sessions, mission_id: str):
    """Mission ``mission_id`` as stored now."""
    with sessions() as session:
        found = crud.get_mission(session, mission_id)
        assert found is not None
        return found[0]


def lease_of(sessions, job_id: int) -> float:
    """The job's lease end (epoch seconds)."""
    with sessions() as session:
        job = session.get(Job, job_id)
        assert job is not None and job.lease_until is not None
        return job.lease_until


def test_job_lost_three_times_fails_gave_up_and_is_never_claimed_again(sessions):
    """Three claims whose leases run out (a worker killed each time; times are faked): the job is not
    claimable once more, retire_lost_jobs fails it gave_up, and the next mission is claimed."""
    poison, other = submit(sessions), submit(sessions)
    start = time.time()
    for attempt in (1, 2, 3):
        with sessions() as session:  # each worker dies right after its claim: its 10 s lease runs out
            claim = crud.claim_job(session, f"w{attempt}", 10.0, max_lost=3, now=start + 100 * attempt)
        assert claim is not None and claim.attempts == attempt
        assert mission_of_job(sessions, claim.job_id) == poison
    with sessions() as session:
        taken = crud.claim_job(session, "w4", 10.0, max_lost=3, now=start + 400)
    assert taken is not None and mission_of_job(sessions, taken.job_id) == other  # the poison job is skipped
    with sessions() as session:
        assert crud.retire_lost_jobs(session, 3, now=start + 400) == [poison]
        assert crud.retire_lost_jobs(session, 3, now=start + 400) == []  # once
    failed = mission(sessions, poison)
    assert (failed.status, failed.error_code) == ("failed", "gave_up")
    assert "3 attempts" in failed.error
    with sessions() as session:  # never again, whatever the clock: only the other job (its lease lost) comes
        again = crud.claim_job(session, "w5", 10.0, max_lost=3, now=start + 10_000)
        assert again is not None and again.job_id == taken.job_id
        assert crud.claim_job(session, "w6", 10.0, max_lost=3, now=start + 10_000) is None


def test_lease_lost_fewer_times_is_claimed_again(sessions):
    """Two lost leases of three allowed: the job is claimed a third time, and retire_lost_jobs leaves it."""
    lost = submit(sessions)
    start = time.time()
    for attempt in (1, 2, 3):
        with sessions() as session:
            claim = crud.claim_job(session, "w", 10.0, max_lost=3, now=start + 100 * attempt)
        assert claim is not None and claim.attempts == attempt
    with sessions() as session:
        assert crud.retire_lost_jobs(session, 3, now=start + 305) == []  # the third lease still runs
    assert mission(sessions, lost).status == "queued"  # start_planning was never called: still queued


@pytest.mark.slow
def test_worker_retires_a_job_that_killed_three_workers_and_plans_the_next(sessions, fresh_database_url, tmp_path):
    """Three workers claim the same job and vanish (leases of 0.2 s); a fourth worker's turn fails it
    gave_up and plans the next mission, done."""
    settings = make_settings(fresh_database_url, tmp_path, lease_s=0.2, max_attempts=3)
    poison = submit(sessions)
    for attempt in (1, 2, 3):
        claim = wait_for(Worker(settings, sessions, name=f"dead-{attempt}").claim, what=f"claim {attempt}")
        assert claim.attempts == attempt and mission_of_job(sessions, claim.job_id) == poison
    wait_for(lambda: lease_of(sessions, claim.job_id) < time.time(), what="the third lease to run out")
    other = submit(sessions)
    finished: list[str] = []
    survivor = Worker(settings, sessions, name="survivor", on_finish=finished.append)
    assert survivor.run_once() is True  # retires the poison job, then plans the next
    assert mission(sessions, other).status == "done"
    assert mission(sessions, poison).error_code == "gave_up"
    assert mission(sessions, other).status == "done"
    assert finished[0] == poison and other in finished


@pytest.mark.slow
def test_plan_far_past_its_budget_is_failed_and_its_planner_stopped(
    sessions, fresh_database_url, tmp_path, monkeypatch
):
    """A planner that never ends (it reports progress every 20 ms): after OVERRUN_FACTOR x budget +
    OVERRUN_SLACK_S (1 x 0.2 + 0.3 s) its mission fails overran_budget, the planner's thread stops
    at its next report, and the worker plans the next mission."""
    settings = make_settings(fresh_database_url, tmp_path, overrun_factor=1.0, overrun_slack_s=0.3)
    stopped = threading.Event()
    real = worker_module.plan_mission

    def endless(request, *, on_progress, **kwargs):
        if request.time_budget_s != 0.2:
            return real(request, on_progress=on_progress, **kwargs)
        try:
            while True:
                on_progress("endless", None)
                time.sleep(0.02)
        finally:
            stopped.set()

    monkeypatch.setattr(worker_module, "plan_mission", endless)
    stuck, other = submit(sessions, budget_s=0.2), submit(sessions, budget_s=0.5)
    worker = Worker(settings, sessions, name="watched")
    began = time.monotonic()
    assert worker.run_once() is True
    assert time.monotonic() - began < 5.0
    failed = mission(sessions, stuck)
    assert (failed.status, failed.error_code) == ("failed", "overran_budget")
    assert "OVERRUN_FACTOR" in failed.error
    wait_for(stopped.is_set, timeout=5.0, what="the planner thread to stop")
    wait_for(lambda: worker.overrunning() == 0, timeout=5.0, what="no overrunning thread")
    assert worker.run_once() is True and mission(sessions, other).status == "done"


@pytest.mark.slow
def test_readyz_reports_a_worker_holding_a_job_past_its_budget(fresh_database_url, tmp_path):
    """A live worker holds a job whose deadline passed: /readyz is 503 with overdue_jobs 1; with a
    second live worker it is 200 and still says overdue_jobs 1."""
    settings = make_settings(fresh_database_url, tmp_path, embedded_worker=False)
    with TestClient(create_app(settings)) as client:
        sessions_ = client.app.state.sessions
        submit(sessions_)
        with sessions_() as session:
            claim = crud.claim_job(session, "busy", 60.0)
            assert claim is not None
            session.execute(update(Job).where(Job.id == claim.job_id).values(deadline_at=time.time() - 1))
            session.commit()
            crud.beat(session, "busy")
        answer = client.get("/readyz")
        assert answer.status_code == 503, answer.text
        assert answer.json()["overdue_jobs"] == 1 and answer.json()["workers"] == 1
        with sessions_() as session:
            crud.beat(session, "free", overrunning=1)
        answer = client.get("/readyz")
        assert answer.status_code == 200, answer.text
        body = answer.json()
        assert (body["status"], body["workers"], body["overdue_jobs"], body["overrunning"]) == ("ok", 2, 1, 1)


@pytest.mark.slow  # four worker start-ups: about 30 s on the loaded 2-core machine
def test_a_job_that_kills_three_real_workers_fails_gave_up_and_the_next_is_planned(pg_url, tmp_path):
    """Real `uavplan worker` processes (PostgreSQL, LEASE_S 1.5): each is SIGKILLed while it holds the
    job of a 30 s mission; after the third, the fourth worker fails it gave_up and plans the next one."""
    import httpx
    from test_service_processes import _mission, _serve, _start, _stop

    from app.core.db import make_engine, make_session_factory

    env = {"DATABASE_URL": pg_url, "WEIGHTS_DIR": str(tmp_path), "LEASE_S": "1.5", "POLL_S": "0.1"}
    server, url = _serve(env, tmp_path / "serve.log", "--no-worker")
    engine = make_engine(pg_url)
    jobs = make_session_factory(engine)
    workers = []
    try:
        poison = httpx.post(f"{url}/plan?wait=false", json=_mission(30.0)).json()["id"]

        def attempts() -> int:
            with jobs() as session:
                return session.scalars(select(Job.attempts).where(Job.mission_id == poison)).one()

        for n in (1, 2, 3):
            workers.append(_start(["worker"], env, tmp_path / f"worker{n}.log"))
            wait_for(lambda n=n: attempts() == n, timeout=60, what=f"worker {n} to claim the job")
            workers[-1].kill()  # mid-job: the planner has up to 30 s to go
            workers[-1].wait()

        def lease_left() -> float:
            with jobs() as session:
                until = session.scalars(select(Job.lease_until).where(Job.mission_id == poison)).one()
            return (until or 0.0) - time.time()

        # The fourth worker must find the third lease run out, else it claims the next mission first
        # (a worker that starts within LEASE_S of the kill) and the order under test is luck.
        wait_for(lambda: lease_left() < 0, timeout=30, what="the third worker's lease to run out")
        following = httpx.post(f"{url}/plan?wait=false", json=_mission(1.0)).json()["id"]
        workers.append(_start(["worker"], env, tmp_path / "worker4.log"))
        status = lambda mission_id: httpx.get(f"{url}/missions/{mission_id}").json()  # noqa: E731
        wait_for(lambda: status(following)["status"] in ("done", "failed"), timeout=60, what="the next mission")
        assert (status(poison)["status"], status(poison)["error_code"]) == ("failed", "gave_up")
        assert status(following)["status"] == "done" and attempts() == 3
    finally:
        for proc in (*workers, server):
            _stop(proc)
        engine.dispose()
