"""Training jobs of the workers: train the router (POMO) or the allocator (C-ACT), score the new
weights and the active version's on the same fixed validation set, register the new version, and
activate it only if it scores at least as well. Imported only by workers; the one service module
that reaches torch.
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

__all__ = ["cact_run_config", "run_training", "score_allocator", "score_weights"]

log = logging.getLogger("uavplan.training")

_ROOT = Path(__file__).resolve().parents[1]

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


def score_allocator(allocator_weights: Path, router_weights: Path, config) -> float:
    """Mean scaled J of ``allocator_weights`` on the fixed validation missions of a C-ACT ``config``,
    its greedy allocations routed greedily by ``router_weights``.

    The trainer's own routine (:func:`models.neural.cact.validate` on the ``val_size`` missions
    drawn from ``val_seed``), so any two allocators scored with the same router are compared on
    the very same missions and routing.
    """
    from models.neural import load_weights
    from models.neural.allocator import load_allocator_weights
    from models.neural.cact import validate
    from models.neural.train import resolve_device

    device = resolve_device(config.device)
    missions = _validation_missions(config.data, config.val_size, config.val_seed)
    allocator, router = load_allocator_weights(allocator_weights, device), load_weights(router_weights, device)
    return validate(allocator, router, missions, device, config.virtual_agent, config.candidate_slack)


@lru_cache(maxsize=2)
def _validation_missions(data, size: int, seed: int) -> list:
    """The C-ACT validation missions, drawn as :func:`models.neural.cact.train_cact` draws them."""
    import numpy as np

    return [data.draw(np.random.default_rng([seed, i])) for i in range(size)]


def cact_run_config(base, *, steps: int, batch_size: int, router_weights: str | None, device: str):
    """``base`` (a ``CactTrainConfig``) cut to ``steps`` (Phases 0, II and III, split in ``base``'s ratio)
    and ``batch_size``, starting from ``router_weights`` (None: ``base``'s own, relative to the checkout)."""
    phase0 = round(steps * base.phase0_steps / base.steps)
    phase3 = min(round(steps * base.phase3_steps / base.steps), steps - phase0)
    if router_weights is None and base.router_weights:  # "" stays "": a fresh router (smoke configs)
        own = Path(base.router_weights)
        router_weights = str(own if own.is_absolute() else _ROOT / own)
    return dataclasses.replace(
        base,
        phase0_steps=phase0,
        phase2_steps=steps - phase0 - phase3,
        phase3_steps=phase3,
        batch_size=batch_size,
        router_weights=router_weights or "",
        device=device,
    )


def run_training(worker, claim) -> None:
    """Run the training run of ``claim``'s job to the end (called by :class:`app.worker.Worker`)."""
    with worker.sessions() as session:
        model = session.get(TrainingRun, session.get(Job, claim.job_id).training_run_id).model
    if model == "c-act":
        _train_allocator(worker, claim)
    else:
        _train_router(worker, claim)


def _train_router(worker, claim) -> None:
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
    result = _train_watched(
        worker, run_id, out_dir, options["steps"], lambda: train_router(config, out_dir, resume=True, progress=False)
    )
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
        baseline_id, baseline_path = _active(worker, "router")
        baseline_reward = _score_or_none(score_weights, baseline_path, config) if baseline_path else None
        if _finish(worker, claim, run_id, trained, baseline_id, baseline_reward, progress) != "stale":
            return
    raise RuntimeError("the active router version kept changing; the run's version was not registered")


def _finish(worker, claim, run_id, trained, baseline_id, baseline_reward, progress) -> str:
    """Register the run's version (active if it scores at least ``baseline_reward``) in one transaction."""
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
    return outcome


def _train_allocator(worker, claim) -> None:
    """C-ACT (Phases II and III) from the active router; the allocator becomes an ``allocator`` version."""
    from models.neural.cact import export_cact, train_cact
    from models.neural.cact_config import load_cact_config

    settings = worker.settings
    # 1. The run's options, and the router it starts from: the active router version's file, fixed in
    #    the run's config at its first start (a job taken up again resumes from the same router).
    with worker.sessions() as session, session.begin():
        job = session.get(Job, claim.job_id)
        run = session.get(TrainingRun, job.training_run_id)
        options = dict(run.config)
        if "router_weights" not in options:
            router = crud.active_model(session, "router")
            usable = router is not None and Path(router.path).is_file()
            options["router_version_id"] = router.id if usable else None
            options["router_weights"] = router.path if usable else None
            run.config = options
        run_id = run.id
        run.status, run.progress = "running", {"step": 0, "steps": options["steps"]}
    config = cact_run_config(
        load_cact_config(settings.cact_config),
        steps=options["steps"],
        batch_size=options["batch_size"],
        router_weights=options["router_weights"],
        device=settings.device,
    )
    # 2. Train; a job taken up again after a dead worker resumes from the run's latest checkpoint.
    out_dir = settings.weights_dir / "runs" / f"run-{run_id}"
    result = _train_watched(
        worker, run_id, out_dir, config.steps, lambda: train_cact(config, out_dir, resume=True, progress=False)
    )
    # 3. The best checkpoint's allocator becomes this run's weights file; its Phase III router is kept beside it.
    weights = settings.weights_dir / f"allocator-run{run_id}.pt"
    own_router = settings.weights_dir / f"allocator-run{run_id}.router.pt"
    export_cact(out_dir, weights, own_router)
    name, digest = f"allocator-run{run_id}", crud.file_sha256(weights)
    progress = {"step": result.step, "steps": options["steps"], "best_val": result.best_val}
    # 4. Score the new and the active allocator with the same router (the active router version's, the
    #    one missions plan with; the run's own where none is active) on the same missions, then register
    #    in one transaction; should another run have switched the active allocator meanwhile, score that one.
    scores: dict[str, float] = {}
    for _ in range(_REGISTER_ATTEMPTS):
        router_path = _active(worker, "router")[1]
        if router_path is None or not router_path.is_file():
            router_path = own_router
        router_sha = crud.file_sha256(router_path)
        if router_sha not in scores:
            scores[router_sha] = score_allocator(weights, router_path, config)
        baseline_id, baseline_path = _active(worker, "allocator")
        baseline_reward = _score_or_none(score_allocator, baseline_path, router_path, config) if baseline_path else None
        trained = crud.TrainedVersion(
            name=name,
            path=str(weights),
            sha256=digest,
            val_set=crud.allocator_validation_set_key(config.to_dict(), router_sha),
            val_reward=scores[router_sha],
            kind="allocator",
        )
        if _finish(worker, claim, run_id, trained, baseline_id, baseline_reward, progress) != "stale":
            return
    raise RuntimeError("the active allocator version kept changing; the run's version was not registered")


def _train_watched(worker, run_id: int, out_dir: Path, steps: int, train):
    """``train()``, copying its progress from ``out_dir/log.csv`` into the training run meanwhile."""
    stop = threading.Event()
    watcher = threading.Thread(target=_watch_progress, args=(worker, run_id, out_dir, steps, stop), daemon=True)
    watcher.start()
    try:
        return train()
    finally:
        stop.set()
        watcher.join()


def _active(worker, kind: str) -> tuple[int | None, Path | None]:
    """The id and weights file of the active version of ``kind``, or (None, None)."""
    with worker.sessions() as session:
        row = session.execute(
            select(ModelVersion.id, ModelVersion.path).where(ModelVersion.kind == kind, ModelVersion.active.is_(True))
        ).first()
    return (row.id, Path(row.path)) if row is not None else (None, None)


def _score_or_none(score, weights: Path, *args) -> float | None:
    """``score(weights, *args)`` of the active version's weights; None when they cannot be read here."""
    try:
        return score(weights, *args)
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        log.warning("cannot score the active weights %s (%s); the new version replaces them", weights, exc)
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
