"""Training jobs of the workers: train the router (POMO) or the allocator (C-ACT), score the new
weights and the active version's on the same fixed validation set, register the new version, and
activate it only if it scores at least as well. Imported only by workers; the one service module
that reaches torch. Every database read and write goes through :mod:`app.crud`.

A run is one function per model kind (:func:`_train_router`, :func:`_train_allocator`: the
training framework of :mod:`models.neural.training` through the kind's trainer, then the export)
between what both share: starting the run, copying its progress, and registering its version.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

from sqlalchemy.exc import OperationalError

from . import crud

__all__ = ["cact_run_config", "run_training", "score_allocator", "score_weights"]

log = logging.getLogger("uavplan.training")

_ROOT = Path(__file__).resolve().parents[1]

#: Registrations tried before giving up while other runs keep activating versions.
_REGISTER_ATTEMPTS = 5
#: Seconds between copies of the step count from log.csv into the training run.
PROGRESS_EVERY_S = 1.0

#: How a run's weights are scored now: the validation set's key and a scorer of a weights file.
Scoring = Callable[[object], tuple[str, Callable[[Path], float]]]


def score_weights(weights: Path, config) -> float:
    """Mean greedy reward of ``weights`` on the fixed validation set of ``config``.

    The trainer's own routine (``evaluate_greedy`` on the ``val_size`` sub-problems drawn from
    ``val_seed``), so the score of a freshly trained ``best`` checkpoint equals the run's best
    validation reward, and any two weights files are compared on the very same sub-problems.
    """
    from models.neural.checkpoint import load_weights
    from models.neural.device import resolve_device
    from models.neural.train import evaluate_greedy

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
    from models.neural.allocator import load_allocator_weights
    from models.neural.cact import validate
    from models.neural.checkpoint import load_weights
    from models.neural.device import resolve_device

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


@dataclasses.dataclass(frozen=True)
class _Trained:
    """A finished run's weights file, to register as a version of ``kind``."""

    kind: str
    weights: Path
    progress: dict
    scoring: Scoring


def run_training(worker, claim) -> None:
    """Run the training run of ``claim``'s job to the end (called by :class:`app.worker.Worker`)."""
    # 1. The run's options; it is running from now on (a C-ACT run pins the active router first).
    with worker.sessions() as session:
        allocator = crud.training_run_of_job(session, claim.job_id).model == "c-act"
        run_id, options = crud.start_training_run(session, claim.job_id, pin_router=allocator)
    # 2. Train and export; a job taken up again after a dead worker resumes from the run's latest checkpoint.
    out_dir = worker.settings.weights_dir / "runs" / f"run-{run_id}"
    trained = (_train_allocator if allocator else _train_router)(worker, run_id, options, out_dir)
    # 3. Score and register (activate if at least as good as the active version).
    _register(worker, claim, run_id, trained)


def _train_router(worker, run_id: int, options: dict, out_dir: Path) -> _Trained:
    """POMO from the service's router config; the best checkpoint becomes ``router-run<id>.pt``,
    scored on the config's validation sub-problems."""
    from models.neural.config import load_config
    from models.neural.train import export_weights, train_router

    settings = worker.settings
    config = dataclasses.replace(
        load_config(settings.train_config),
        steps=options["steps"],
        batch_size=options["batch_size"],
        device=settings.device,
    )
    result = _train_watched(worker, run_id, out_dir, options["steps"],
                            lambda: train_router(config, out_dir, resume=True, progress=False))  # fmt: skip
    weights = settings.weights_dir / f"router-run{run_id}.pt"
    export_weights(out_dir, weights)

    def scoring(worker) -> tuple[str, Callable[[Path], float]]:
        return crud.validation_set_key(config.to_dict()), lambda file: score_weights(file, config)

    return _Trained("router", weights, _progress(result, options), scoring)


def _train_allocator(worker, run_id: int, options: dict, out_dir: Path) -> _Trained:
    """C-ACT (Phases 0, II and III) from the run's pinned router; the best checkpoint's allocator becomes
    ``allocator-run<id>.pt`` (its Phase III router kept beside it), scored with the router missions
    plan with: the active router version's, the run's own where none is active."""
    from models.neural.cact import export_cact, train_cact
    from models.neural.cact_config import load_cact_config

    settings = worker.settings
    config = cact_run_config(
        load_cact_config(settings.cact_config),
        steps=options["steps"],
        batch_size=options["batch_size"],
        router_weights=options["router_weights"],
        device=settings.device,
    )
    result = _train_watched(worker, run_id, out_dir, options["steps"],
                            lambda: train_cact(config, out_dir, resume=True, progress=False))  # fmt: skip
    weights = settings.weights_dir / f"allocator-run{run_id}.pt"
    own_router = settings.weights_dir / f"allocator-run{run_id}.router.pt"
    export_cact(out_dir, weights, own_router)

    def scoring(worker) -> tuple[str, Callable[[Path], float]]:
        router = _active(worker, "router")[1]
        if router is None or not router.is_file():
            router = own_router
        key = crud.allocator_validation_set_key(config.to_dict(), crud.file_sha256(router))
        return key, lambda file: score_allocator(file, router, config)

    return _Trained("allocator", weights, _progress(result, options), scoring)


def _progress(result, options: dict) -> dict:
    return {"step": result.step, "steps": options["steps"], "best_val": result.best_val}


def _register(worker, claim, run_id: int, trained: _Trained) -> None:
    """Score the run's weights and the active version's on the same validation set, then register (and
    maybe activate) in one transaction; should another run have switched the active version (or the
    router an allocator is scored with) meanwhile, score again against the new one."""
    scores: dict[str, float] = {}
    name, digest = trained.weights.stem, crud.file_sha256(trained.weights)
    for _ in range(_REGISTER_ATTEMPTS):
        val_set, score = trained.scoring(worker)
        if val_set not in scores:
            scores[val_set] = score(trained.weights)
        baseline_id, baseline_path = _active(worker, trained.kind)
        baseline_reward = _score_or_none(score, baseline_path) if baseline_path else None
        version = crud.TrainedVersion(name=name, path=str(trained.weights), sha256=digest, val_set=val_set,
                                      val_reward=scores[val_set], kind=trained.kind)  # fmt: skip
        if _finish(worker, claim, run_id, version, baseline_id, baseline_reward, trained.progress) != "stale":
            return
    raise RuntimeError(f"the active {trained.kind} version kept changing; the run's version was not registered")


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
        return crud.active_weights(session, kind)


def _score_or_none(score: Callable[[Path], float], weights: Path) -> float | None:
    """``score(weights)`` of the active version's weights; None when they cannot be read here."""
    try:
        return score(weights)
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
            with worker.sessions() as session:
                crud.set_training_progress(session, run_id, {"step": step, "steps": steps})
        except OperationalError:
            log.warning("progress of training run %s not written; retrying", run_id)
