"""Training jobs of the workers: train the router, register the version, activate it if it validates
at least as well as the active one. Imported only by workers; the one service module that reaches torch.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

from sqlalchemy import update

from . import crud
from .tables import Job, ModelVersion, TrainingRun

__all__ = ["run_training"]

_ROOT = Path(__file__).resolve().parents[1]
#: The small config a retraining starts from; the request sets steps and batch size.
BASE_CONFIG = _ROOT / "configs" / "router_smoke.json"


def run_training(worker, claim) -> None:
    """Run the training run of ``claim``'s job to the end (called by :class:`app.worker.Worker`)."""
    from models.neural import export_weights, load_config, train_router

    with worker.sessions() as session, session.begin():
        job = session.get(Job, claim.job_id)
        run = session.get(TrainingRun, job.training_run_id)
        run_id, options = run.id, dict(run.config)
        run.status, run.progress = "running", {"step": 0, "steps": options["steps"]}
    settings = worker.settings
    config = load_config(BASE_CONFIG)
    config = dataclasses.replace(
        config, steps=options["steps"], batch_size=options["batch_size"], device=settings.device
    )
    out_dir = settings.weights_dir / "runs" / f"run-{run_id}"
    stop = threading.Event()
    watcher = threading.Thread(
        target=_watch_progress, args=(worker, run_id, out_dir, options["steps"], stop), daemon=True
    )
    watcher.start()
    try:
        result = train_router(config, out_dir, resume=True, progress=False)
    finally:
        stop.set()
    weights = settings.weights_dir / f"router-run{run_id}.pt"
    export_weights(out_dir, weights)
    with worker.sessions() as session:
        version = ModelVersion(
            kind="router",
            name=f"router-run{run_id}",
            path=str(weights),
            val_reward=result.best_val,
            training_run_id=run_id,
        )
        session.add(version)
        session.flush()
        activated = crud.activate_if_better(session, version)  # commits
        if not worker._finish_job(session, claim, "done"):
            session.rollback()
            return
        session.execute(
            update(TrainingRun)
            .where(TrainingRun.id == run_id)
            .values(
                status="done",
                finished_at=time.time(),
                model_version_id=version.id,
                progress={
                    "step": result.step,
                    "steps": options["steps"],
                    "best_val": result.best_val,
                    "activated": float(activated),
                },
            )
        )
        session.commit()


def _watch_progress(worker, run_id: int, out_dir: Path, steps: int, stop: threading.Event) -> None:
    """Copy the step count from the run's log.csv into the training run every second."""
    while not stop.wait(1.0):
        log = out_dir / "log.csv"
        if not log.exists():
            continue
        lines = log.read_text().strip().splitlines()[1:]
        if lines:
            step = float(lines[-1].split(",")[0])
            with worker.sessions() as session, session.begin():
                session.execute(
                    update(TrainingRun).where(TrainingRun.id == run_id).values(progress={"step": step, "steps": steps})
                )
