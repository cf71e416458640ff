"""The training run loop, written once for the router (POMO) and the allocator (C-ACT).

A model kind is a :class:`Task`: its networks and optimisers, one training
step, a validation score and its own log columns. :func:`run` does the rest:

1. open the process (torchrun's ``WORLD_SIZE`` / ``RANK`` / ``LOCAL_RANK``:
   gloo on CPU, nccl on CUDA) and seed torch;
2. build the task's networks, from the start weights or, on resume, from
   ``latest.pt`` (the config must match the checkpoint's but for the
   config class's ``resumable`` fields);
3. wrap them for data parallelism, write ``config.json``, restart
   ``log.csv`` at the resumed step, record the start weights and command;
4. loop: a training step; every ``checkpoint_every`` steps and at every
   validation (every ``val_every`` steps and the last) average the train
   reward over the processes, score the validation set (process 0), tell
   every process whether it improved (the task may copy a baseline), write
   ``best.pt`` (when it improved) and ``latest.pt``, and append a log row.

Process 0 alone validates, writes and logs; the others wait at a barrier.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Protocol

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from ..checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from ..config import TrainConfig
from ..device import resolve_device
from .rundir import BEST, CONFIG, LATEST, append_log, record_start, start_log

__all__ = [
    "RunResult",
    "Stopped",
    "Task",
    "TaskBase",
    "broadcast_flag",
    "check_resumable",
    "distributed",
    "hardware",
    "mean_over_ranks",
    "run",
    "start_process",
]


class Task(Protocol):
    """One model kind's part of a training run (:func:`run` does the rest)."""

    #: The ``uavplan train`` sub-command (also the progress bar's label).
    kind: str

    @property
    def log_columns(self) -> tuple[str, ...]:
        """Columns of ``log.csv``: ``step``, the kind's own (:meth:`log_fields`), ``train_reward``,
        ``val_reward``, ``wall_s`` in any order (read-only: a task's class constant)."""

    @property
    def config(self) -> TrainConfig:
        """The run's config (its ``steps`` and ``seed``, schedule and device)."""
        ...

    @property
    def start_weights(self) -> str:
        """The weights file a fine-tuning run starts from (``""``: the seed's random weights)."""
        ...

    def build(self, device: torch.device, fresh: bool) -> None:
        """Make the networks and optimisers on ``device``; ``fresh`` (not resuming): load the start weights."""

    def load_state(self, model: dict, optimizer: dict) -> None:
        """Restore the networks and optimisers from a checkpoint's ``model`` and ``optimizer``."""

    def state(self) -> tuple[dict, dict]:
        """The ``model`` and ``optimizer`` parts of a checkpoint."""
        ...

    def distribute(self, world: int, device: torch.device) -> None:
        """Wrap the trained networks for data parallelism (``world`` > 1)."""

    def prepare_validation(self, device: torch.device) -> None:
        """Draw the fixed validation set (process 0 only)."""

    def step(self, step: int, rank: int, world: int) -> float:
        """Training step ``step`` (0-based) on process ``rank``; returns the value logged as train_reward."""
        ...

    def validate(self) -> float:
        """The validation score (higher is better)."""
        ...

    def improved(self) -> None:
        """The validation score improved (called on every process)."""

    def log_fields(self, step: int, world: int) -> dict:
        """The kind's own columns of the log row written after ``step`` steps."""
        ...


class TaskBase:
    """The common part of the tasks: the run's config, and the config field that names the start weights."""

    #: The config field naming the weights a fine-tuning run starts from.
    start_field: ClassVar[str]

    def __init__(self, config: TrainConfig) -> None:
        self.config = config

    @property
    def start_weights(self) -> str:
        """The weights file a fine-tuning run starts from (``""``: the seed's random weights)."""
        return getattr(self.config, self.start_field)


@dataclass(frozen=True)
class RunResult:
    """Where a run stopped: its step, best validation score, total wall time (s) and folder."""

    step: int
    best_val: float
    wall_s: float
    out_dir: Path


def hardware(device: torch.device, world_size: int) -> dict:
    """What the run ran on: torch threads, platform, device, world size."""
    return {
        "torch": str(torch.__version__),
        "torch_threads": torch.get_num_threads(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "device": str(device) if device.type != "cuda" else torch.cuda.get_device_name(device),
        "world_size": world_size,
    }


def start_process(device_name: str, num_threads: int) -> tuple[int, int, torch.device, bool]:
    """This training process under torchrun (or alone): world size, rank, device, and whether it opened
    the process group (gloo on CPU, nccl on CUDA) and so must close it; sets the torch threads."""
    world, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
    device = resolve_device(device_name, int(os.environ.get("LOCAL_RANK", "0")))
    owns_group = world > 1 and not dist.is_initialized()
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if owns_group:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if num_threads:
        torch.set_num_threads(num_threads)
    return world, rank, device, owns_group


def distributed(module: nn.Module, world: int, device: torch.device) -> nn.Module:
    """``module`` wrapped in DistributedDataParallel when ``world`` > 1, else itself."""
    if world == 1:
        return module
    return DistributedDataParallel(module, device_ids=[device.index] if device.type == "cuda" else None)


def mean_over_ranks(value: float, device, world: int) -> float:
    """The mean of ``value`` over the processes of a data-parallel run (``value`` itself for one)."""
    if world == 1:
        return value
    tensor = torch.tensor([value], dtype=torch.float64, device=device)
    dist.all_reduce(tensor)
    return float(tensor) / world


def broadcast_flag(flag: bool, device, world: int) -> bool:
    """Process 0's ``flag`` on every process."""
    if world == 1:
        return flag
    tensor = torch.tensor([int(flag)], device=device)
    dist.broadcast(tensor, 0)
    return bool(tensor)


def check_resumable(saved: dict, config: TrainConfig) -> None:
    """``ValueError`` unless ``config`` differs from a checkpoint's ``saved`` config only in its class's
    ``resumable`` fields (fields newer than the checkpoint count at their defaults)."""
    current, defaults = config.to_dict(), type(config)().to_dict()
    changed = sorted(k for k in current if current[k] != saved.get(k, defaults[k]) and k not in config.resumable)
    if changed:
        raise ValueError(f"cannot resume: {', '.join(changed)} differ(s) from the checkpoint's config.")


class Stopped(Exception):
    """A run stopped on request (``run(..., stop=...)``) at ``step``, its latest checkpoint written."""

    def __init__(self, step: int) -> None:
        super().__init__(f"training stopped on request at step {step}")
        self.step = step


def run(
    task: Task,
    out_dir: str | Path,
    resume: bool = True,
    progress: bool = True,
    command: str = "",
    stop: Callable[[], bool] | None = None,
) -> RunResult:
    """Train (or resume) ``task`` up to ``task.config.steps``, writing its run folder ``out_dir``.

    Parameters
    ----------
    task
        The model kind's networks, step and validation.
    out_dir
        The run folder (:mod:`.rundir`).
    resume
        Continue from ``out_dir/latest.pt`` when it exists.
    progress
        Show a tqdm progress bar (process 0 only).
    command
        The command line that started the run, kept in ``command.txt`` for the manifest.
    stop
        Asked after every step (process 0's answer counts): when it returns True the latest
        checkpoint is written and :class:`Stopped` is raised, so a later ``resume`` continues.
    """
    config = task.config
    world, rank, device, owns_group = start_process(config.device, config.num_threads)
    out_dir = Path(out_dir)
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    # 1. The networks and optimisers: fresh from the seed (or the start weights), or the latest checkpoint.
    torch.manual_seed(config.seed)
    resuming = resume and (out_dir / LATEST).exists()
    task.build(device, fresh=not resuming)
    step, wall_s, best_val = 0, 0.0, -math.inf
    if resuming:
        saved = load_checkpoint(out_dir / LATEST)
        check_resumable(saved.config, config)
        task.load_state(saved.model, saved.optimizer)
        torch.set_rng_state(saved.torch_rng)
        step, wall_s, best_val = saved.step, saved.wall_s, saved.best_val
    task.distribute(world, device)
    info = hardware(device, world)
    if rank == 0:
        (out_dir / CONFIG).write_text(json.dumps(config.to_dict(), indent=2) + "\n")
        start_log(out_dir, task.log_columns, step)
        if step == 0:  # what the run started from, and how, for the manifest
            record_start(out_dir, task.start_weights, command)
        task.prepare_validation(device)
    bar = tqdm(total=config.steps, initial=step, disable=not (progress and rank == 0), desc=task.kind, unit="step")
    tic, rewards = time.perf_counter(), []
    # 2. The loop: a training step, then now and then a validation, checkpoints and a log row.
    while step < config.steps:
        rewards.append(task.step(step, rank, world))
        step += 1
        bar.update()
        stopping = stop is not None and broadcast_flag(rank == 0 and stop(), device, world)
        validating = step % config.val_every == 0 or step == config.steps
        if not (validating or stopping or step % config.checkpoint_every == 0):
            continue
        train_reward = mean_over_ranks(float(np.mean(rewards)), device, world)
        rewards = []
        val = task.validate() if validating and rank == 0 else None
        improved = broadcast_flag(val is not None and val > best_val, device, world)
        if improved:  # e.g. C-ACT's baseline copies the allocator (Algorithm 1 line 29), on every process
            best_val = val if val is not None else best_val
            task.improved()
        if rank == 0:
            now = wall_s + time.perf_counter() - tic
            model, optimizer = task.state()
            state = Checkpoint(step, now, best_val, model, optimizer, torch.get_rng_state(), config.to_dict(), info)
            if improved:
                save_checkpoint(out_dir / BEST, state)
            save_checkpoint(out_dir / LATEST, state)
            row = task.log_fields(step, world) | {
                "step": step,
                "train_reward": f"{train_reward:.6f}",
                "val_reward": "" if val is None else f"{val:.6f}",
                "wall_s": f"{now:.1f}",
            }
            append_log(out_dir, task.log_columns, row)
            bar.set_postfix(train=f"{train_reward:.3f}", val="-" if val is None else f"{val:.3f}")
        if world > 1:
            dist.barrier()
        if stopping:
            bar.close()
            if owns_group:
                dist.destroy_process_group()
            raise Stopped(step)
    bar.close()
    wall_s += time.perf_counter() - tic
    if owns_group:
        dist.destroy_process_group()
    return RunResult(step, best_val, wall_s, out_dir)
