"""Training jobs of the workers: train the router, score the new weights and the active version's on
the same fixed validation set, register the new version, and activate it only if it scores at least
as well. Imported only by workers; the one service module that reaches torch.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from functools import lru_cache
from pathlib import Path

from sqlalchemy import select, update
from sqlalchemy.exc import OperationalError

from . import crud
from .tables import Job, ModelVersion, TrainingRun

__all__ = ["run_training", "score_weights"]

log = logging.getLogger("uavplan.training")

#: Registrations tried before giving up while other runs keep activating versions.
_REGISTER_ATTEMPTS = 5
#: Seconds between copies of the step count from log.csv into the training run.
PROGRESS_EVERY_S = 1.0


def score_weights(weights: Path, config) -> float:
    """Mean greedy reward of ``weights`` on the fixed validation set of ``config``.

    The trainer's own routine (``evaluate_greedy`` on the ``val_size`` sub-problems drawn from
    ``val_seed``), so the score of a freshly trained ``best`` checkpoint equals the run's best
    validation reward, and any two weights files are compared on the very same sub-problems.
    """
    from models.neural import load_weights
    from models.neural.train import evaluate_greedy, resolve_device

    device = resolve_device(config.device)
    return evaluate_greedy(load_weights(weights, device), _validation_batch(config, str(device)))


@lru_cache(maxsize=2)
def _validation_batch(config, device: str):
    from models.neural.features import build_batch, normalise
    from models.neural.subproblems import validation_set

    subs = validation_set(config.data, config.val_size, config.val_seed)
    return build_batch([normalise(s) for s in subs]).to(device)


def run_training(worker, claim) -> None:
    """Run the training run of ``claim``'s job to the end (called by :class:`app.worker.Worker`)."""
    from models.neural import export_weights, load_config, train_router

    # 1. The run's options; it is running from now on.
    with worker.sessions() as session, session.begin():
        job = session.get(Job, claim.job_id)
        run = session.get(TrainingRun, job.training_run_id)
        run_id, options = run.id, dict(run.config)
        run.status, run.progress = "running", {"step": 0, "steps": options["steps"]}
    settings = worker.settings
    config = dataclasses.replace(
        load_config(settings.train_config),
        steps=options["steps"],
        batch_size=options["batch_size"],
        device=settings.device,
    )
    # 2. Train; a job taken up again after a dead worker resumes from the run's latest checkpoint.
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
        watcher.join()
    # 3. The best checkpoint becomes this run's weights file, scored on the config's validation set.
    weights = settings.weights_dir / f"router-run{run_id}.pt"
    export_weights(out_dir, weights)
    trained = crud.TrainedVersion(
        name=f"router-run{run_id}",
        path=str(weights),
        sha256=crud.file_sha256(weights),
        val_set=crud.validation_set_key(config.to_dict()),
        val_reward=score_weights(weights, config),
    )
    progress = {"step": result.step, "steps": options["steps"], "best_val": result.best_val}
    # 4. Score the active version on the same set, then register (and maybe activate) in one
    #    transaction; should another run have switched the active version meanwhile, score that one.
    for _ in range(_REGISTER_ATTEMPTS):
        baseline_id, baseline_path = _active_router(worker)
        baseline_reward = _score_or_none(baseline_path, config) if baseline_path is not None else None
        with worker.sessions() as session:
            outcome = crud.finish_training_run(
                session,
                job_id=claim.job_id,
                token=claim.token,
                run_id=run_id,
                trained=trained,
                baseline_id=baseline_id,
                baseline_reward=baseline_reward,
                progress=progress,
            )
        log.info("training run %s: %s (%.4f vs %s)", run_id, outcome, trained.val_reward, baseline_reward)
        if outcome != "stale":
            return
    raise RuntimeError("the active router version kept changing; the run's version was not registered")


def _active_router(worker) -> tuple[int | None, Path | None]:
    with worker.sessions() as session:
        row = session.execute(
            select(ModelVersion.id, ModelVersion.path).where(
                ModelVersion.kind == "router", ModelVersion.active.is_(True)
            )
        ).first()
    return (row.id, Path(row.path)) if row is not None else (None, None)


def _score_or_none(weights: Path, config) -> float | None:
    """The validation reward of the active version's weights; None when they cannot be read here."""
    try:
        return score_weights(weights, config)
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        log.warning("cannot score the active router weights %s (%s); the new version replaces them", weights, exc)
        return None


def _watch_progress(worker, run_id: int, out_dir: Path, steps: int, stop: threading.Event) -> None:
    """Copy the step count from the run's log.csv into the training run, every PROGRESS_EVERY_S."""
    while not stop.wait(PROGRESS_EVERY_S):
        try:
            lines = (out_dir / "log.csv").read_text().strip().splitlines()[1:]
            step = float(lines[-1].split(",")[0]) if lines else None
        except (OSError, ValueError):  # not written yet, or a line half written
            continue
        if step is None:
            continue
        try:
            with worker.sessions() as session, session.begin():
                session.execute(
                    update(TrainingRun)
                    .where(TrainingRun.id == run_id, TrainingRun.status == "running")
                    .values(progress={"step": step, "steps": steps})
                )
        except OperationalError:
            log.warning("progress of training run %s not written; retrying", run_id)
