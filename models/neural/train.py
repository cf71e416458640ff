"""POMO training of the routing policy (Section 4.5, Phase I; Algorithm 1, lines 2-13).

Each step draws ``batch_size`` sub-problems (:mod:`.subproblems`), rolls each
out by sampling under its ``N_aug`` symmetries (Eq. (28)) and follows the
gradient of Eq. (34),

    grad J = 1/N_aug sum_m grad log pi(sigma_m | N_k) (R(sigma_m) - R_aug),

with R_aug the mean reward of the N_aug rollouts of the same sub-problem (the
shared baseline), by Adam at a constant learning rate with the gradient norm
clipped. Rewards are the sub-problem objective in the normalised frame
(:mod:`.features`). Data and sampling of step s on process r come from the
seed ``[seed, s, r]``, so a resumed run repeats exactly.

Run with ``torchrun --nproc_per_node P`` to train data-parallel: with
WORLD_SIZE > 1 the policy is wrapped in DistributedDataParallel (gloo on CPU,
nccl on CUDA) and each process draws its own sub-problems; process 0 alone
validates, logs and writes checkpoints.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from .augment import augment
from .checkpoint import (
    BEST,
    CONFIG,
    LATEST,
    LOG,
    LOG_COLUMNS,
    Checkpoint,
    hardware,
    load_checkpoint,
    load_start,
    load_weights,
    record_init,
    save_checkpoint,
)
from .config import RouterTrainConfig
from .decode import Greedy, Sampling
from .features import Subproblem, SubproblemBatch, build_batch, normalise
from .policy import RoutingPolicy
from .subproblems import draw_subproblems, validation_set

__all__ = [
    "TrainResult",
    "evaluate_greedy",
    "mean_over_ranks",
    "resolve_device",
    "size_chunks",
    "start_process",
    "train_router",
]

#: Config fields a resumed run may change (everything else must match the checkpoint).
_RESUMABLE_CHANGES = frozenset({"steps", "val_every", "checkpoint_every", "num_threads", "chunks", "init_weights"})
#: Rows per chunk when scoring the validation set.
_VAL_CHUNK = 512


@dataclass(frozen=True)
class TrainResult:
    """Where a run stopped: its step, best validation reward, total wall time and the trained policy."""

    step: int
    best_val: float
    wall_s: float
    out_dir: Path
    policy: RoutingPolicy


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` -> CUDA (the process's local GPU) when available, else CPU."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("device 'cuda' asked for, but CUDA is not available.")
        return torch.device("cuda", local_rank % torch.cuda.device_count())
    return torch.device("cpu")


@torch.inference_mode()
def evaluate_greedy(policy: RoutingPolicy, batch: SubproblemBatch) -> float:
    """Mean greedy reward (normalised objective) over a batch, scored in chunks."""
    policy.eval()
    rewards = [
        policy(_rows(batch, start, start + _VAL_CHUNK), Greedy()).reward for start in range(0, batch.size, _VAL_CHUNK)
    ]
    policy.train()
    return float(torch.cat(rewards).mean())


def _rows(batch: SubproblemBatch, start: int, stop: int) -> SubproblemBatch:
    return SubproblemBatch(*(getattr(batch, f)[start:stop] for f in batch.__dataclass_fields__))


def size_chunks(subs: list[Subproblem], chunks: int) -> list[list[Subproblem]]:
    """``subs`` sorted by size (stable) and cut into at most ``chunks`` near-equal, non-empty parts."""
    order = sorted(range(len(subs)), key=lambda i: len(subs[i].targets))
    return [[subs[i] for i in part] for part in np.array_split(order, min(chunks, len(subs))) if len(part)]


def _training_reward(result, batch: SubproblemBatch, length_weight: float) -> torch.Tensor:
    """``prize' - length_weight * alpha' * length'`` per rollout: the objective when the weight is 1."""
    return result.prize - length_weight * batch.alpha * result.length


def _train_step(model: torch.nn.Module, optimizer, config: RouterTrainConfig, step: int, rank: int, device) -> float:
    """One step of Eq. (34); returns the mean sampled objective (whatever ``length_weight`` is).

    With ``config.chunks > 1`` the sub-problems are rolled out in size-sorted
    chunks (less padding) and the chunks' gradients are summed: the loss is
    the same mean over all ``batch_size * views`` rollouts.
    """
    rng = np.random.default_rng([config.seed, step, rank])
    subs = draw_subproblems(config.data, config.batch_size, rng)
    views = config.num_augmentations
    generator = torch.Generator(device).manual_seed(int(rng.integers(2**62)))
    optimizer.zero_grad(set_to_none=True)
    parts, total = size_chunks(subs, config.chunks), 0.0
    for index, part in enumerate(parts):
        batch = augment(build_batch([normalise(s) for s in part]).to(device), views)  # len(part) * views rows
        # Under DDP, gradients are averaged over the processes once, at the last chunk's backward.
        sync = index == len(parts) - 1 or not isinstance(model, DistributedDataParallel)
        with contextlib.nullcontext() if sync else model.no_sync():
            result = model(batch, Sampling(generator))
            reward = result.reward.view(len(part), views)  # [chunk, aug], the objective
            shaped = _training_reward(result, batch, config.length_weight).view(len(part), views)
            advantage = (shaped - shaped.mean(1, keepdim=True)).view(-1).float()  # shared baseline R_aug
            loss = -(advantage * result.log_prob).sum() / (config.batch_size * views)
            loss.backward()
        total += float(reward.sum())
    torch.nn.utils.clip_grad_norm_(model.parameters(), config.max_grad_norm)
    optimizer.step()
    return total / (config.batch_size * views)


def _check_resumable(saved: dict, config: RouterTrainConfig) -> None:
    current, defaults = config.to_dict(), RouterTrainConfig().to_dict()  # fields newer than the run: defaults
    changed = sorted(k for k in current if current[k] != saved.get(k, defaults[k]) and k not in _RESUMABLE_CHANGES)
    if changed:
        raise ValueError(f"cannot resume: {', '.join(changed)} differ(s) from the checkpoint's config.")


def _start_log(out_dir: Path, step: int) -> None:
    """Keep the log rows up to ``step`` (those a resumed run has already done), header first."""
    path = out_dir / LOG
    rows = []
    if step and path.exists():
        with path.open(newline="") as handle:
            rows = [row for row in csv.DictReader(handle) if int(row["step"]) <= step]
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, LOG_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def _append_log(out_dir: Path, row: dict) -> None:
    with (out_dir / LOG).open("a", newline="") as handle:
        csv.DictWriter(handle, LOG_COLUMNS).writerow(row)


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


def mean_over_ranks(value: float, device, world: int) -> float:
    """The mean of ``value`` over the processes of a data-parallel run (``value`` itself for one)."""
    if world == 1:
        return value
    tensor = torch.tensor([value], dtype=torch.float64, device=device)
    dist.all_reduce(tensor)
    return float(tensor) / world


def train_router(
    config: RouterTrainConfig, out_dir: str | Path, resume: bool = True, progress: bool = True
) -> TrainResult:
    """Train (or resume training) the routing policy; write checkpoints and ``log.csv`` to ``out_dir``.

    Parameters
    ----------
    config
        The run (see :class:`~models.neural.config.RouterTrainConfig`).
    out_dir
        Run directory: ``latest.pt``, ``best.pt``, ``log.csv``, ``config.json``.
    resume
        Continue from ``out_dir/latest.pt`` when it exists (up to ``config.steps``).
    progress
        Show a tqdm progress bar (process 0 only).
    """
    world, rank, device, owns_group = start_process(config.device, config.num_threads)
    out_dir = Path(out_dir)
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    # 1. The policy and the optimiser: fresh from the seed, or the latest checkpoint.
    torch.manual_seed(config.seed)
    policy = RoutingPolicy(config.policy).to(device)
    resuming = resume and (out_dir / LATEST).exists()
    if config.init_weights and not resuming:  # a resumed run has its weights in the checkpoint
        start = load_start(config.init_weights, load_weights, config.policy, "init_weights", "policy", device)
        policy.load_state_dict(start.state_dict())
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.lr)
    step, wall_s, best_val = 0, 0.0, -math.inf
    if resuming:
        saved = load_checkpoint(out_dir / LATEST)
        _check_resumable(saved.config, config)
        policy.load_state_dict(saved.model)
        optimizer.load_state_dict(saved.optimizer)
        torch.set_rng_state(saved.torch_rng)
        step, wall_s, best_val = saved.step, saved.wall_s, saved.best_val
    ids = [device.index] if device.type == "cuda" else None
    model = DistributedDataParallel(policy, device_ids=ids) if world > 1 else policy
    info = hardware(device, world)
    if rank == 0:
        (out_dir / CONFIG).write_text(json.dumps(config.to_dict(), indent=2) + "\n")
        _start_log(out_dir, step)
        if config.init_weights and step == 0:  # what a fine-tuning run started from, for the manifest
            record_init(out_dir, config.init_weights)
        val_batch = build_batch([normalise(s) for s in validation_set(config.data, config.val_size, config.val_seed)])
        val_batch = val_batch.to(device)
    bar = tqdm(total=config.steps, initial=step, disable=not (progress and rank == 0), desc="router", unit="step")
    tic, rewards = time.perf_counter(), []
    # 2. The loop: a POMO step, then now and then a checkpoint, a log row and a validation.
    while step < config.steps:
        rewards.append(_train_step(model, optimizer, config, step, rank, device))
        step += 1
        bar.update()
        validate = step % config.val_every == 0 or step == config.steps
        if not (validate or step % config.checkpoint_every == 0):
            continue
        train_reward = mean_over_ranks(float(np.mean(rewards)), device, world)
        rewards = []
        if rank == 0:
            val = evaluate_greedy(policy, val_batch) if validate else None
            now = wall_s + time.perf_counter() - tic
            state = Checkpoint(
                step, now, best_val, policy.state_dict(), optimizer.state_dict(), torch.get_rng_state(),
                config.to_dict(), info,
            )  # fmt: skip
            if val is not None and val > best_val:
                best_val = val
                save_checkpoint(out_dir / BEST, Checkpoint(**{**state.__dict__, "best_val": best_val}))
            save_checkpoint(out_dir / LATEST, Checkpoint(**{**state.__dict__, "best_val": best_val}))
            epoch = step * config.batch_size * world / config.epoch_size
            row = {"step": step, "epoch": f"{epoch:.4f}", "train_reward": f"{train_reward:.6f}"}
            row |= {"val_reward": "" if val is None else f"{val:.6f}", "wall_s": f"{now:.1f}", "lr": config.lr}
            _append_log(out_dir, row)
            bar.set_postfix(train=f"{train_reward:.3f}", val="-" if val is None else f"{val:.3f}")
        if world > 1:
            dist.barrier()
    bar.close()
    wall_s += time.perf_counter() - tic
    if owns_group:
        dist.destroy_process_group()
    return TrainResult(step, best_val, wall_s, out_dir, policy)
