"""C-ACT training of the allocator, with the router in Phase III (Section 4.5, Algorithm 1 lines 14-37).

Phase I (the router's POMO pre-training) is :func:`.train.train_router`; its
exported weights are ``config.router_weights``. Then, per step s:

* **Phase 0** (s < ``phase0_steps``; not in the paper, 0 steps by default):
  an imitation warm start. With ``teacher = "kmeans"`` the teacher allocates
  each mission by K-Means (:class:`~models.planners.allocation.KMeansAllocator`),
  the frozen router routes it (POMO-8), and a target's label is the UAV whose
  route serves it, else the virtual agent; with ``teacher = "insertion"`` the
  labels are the environment's own cheapest-insertion policy
  (:func:`.alloc_env.insertion_actions`). The allocator is driven through the environment
  along those labels (teacher forcing; where the mask forbids a label the
  virtual agent stands in) and minimises the cross-entropy of the labels.
  REINFORCE alone (Phase II) learns slowly from a random start; this gives it
  the teacher's allocation to start from.

* **Phase II** (s < ``phase2_steps``, lines 15-30): lambda_s from the cosine
  schedule of line 16 scales every capacity and range, in the allocator's
  mask and in the routing (Eq. (35)). The allocator samples an allocation A
  of each mission, a frozen baseline copy allocates greedily (A_bl), the
  frozen router routes both greedily and J of Eq. (1) on the relaxed mission
  (virtual-agent targets unserved: R_real) gives R and b = b(s, lambda), the
  curriculum-aware greedy-rollout baseline. The allocator follows
  ``grad J = 1/B sum grad log pi(A) (R - b)`` (Eq. (36)) with rewards divided
  by the mission's largest prize. The baseline copies the allocator when the
  validation score (greedy, lambda = 1) improves (line 29).
* **Phase III** (lines 32-37): the same allocator step with lambda = 1, then
  one POMO step (Eq. (34)) of the router on sub-problems built from that
  step's sampled allocations (line 35).

Data and sampling of step s come from the seed ``[seed, s]`` (``[seed, s,
rank]`` for process ``rank`` of a data-parallel run), so a resumed run
repeats. Under torchrun (``WORLD_SIZE`` > 1) the allocator and the router are
wrapped in ``DistributedDataParallel`` (gloo on CPU, nccl on CUDA): every
process draws its own missions, gradients are averaged, process 0 validates,
checkpoints and logs, and tells the others when the baseline copies.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from ..problem import Instance
from .alloc_env import AllocEnv, build_candidate_batch, insertion_actions
from .alloc_reward import relaxed, routed_objectives
from .allocator import AllocatorPolicy, load_allocator_weights, save_allocator_weights
from .augment import augment
from .cact_config import CactTrainConfig
from .checkpoint import (
    BEST,
    CONFIG,
    LATEST,
    LOG,
    Checkpoint,
    hardware,
    load_checkpoint,
    load_start,
    load_weights,
    manifest_path,
    read_init,
    record_init,
    save_checkpoint,
    save_weights,
)
from .config import PolicyConfig
from .decode import Greedy, Sampling
from .features import Subproblem, build_batch, normalise
from .policy import RoutingPolicy
from .train import mean_over_ranks, start_process

__all__ = ["CACT_LOG_COLUMNS", "CactResult", "export_cact", "router_pomo_step", "train_cact", "validate"]

#: Columns of a C-ACT run's ``log.csv``.
CACT_LOG_COLUMNS = ("step", "phase", "lam", "train_reward", "val_reward", "wall_s")
#: The networks a checkpoint holds.
_SAVED = ("allocator", "baseline", "router")
#: Config fields a resumed run may change.
_RESUMABLE_CHANGES = frozenset({"phase3_steps", "val_every", "checkpoint_every", "num_threads", "init_allocator"})


@dataclass(frozen=True)
class CactResult:
    """Where a run stopped: step, best validation score, wall time and both trained networks."""

    step: int
    best_val: float
    wall_s: float
    out_dir: Path
    allocator: AllocatorPolicy
    router: RoutingPolicy


def _scaled(values: np.ndarray, instances: list[Instance]) -> np.ndarray:
    """J divided by each mission's largest prize (the reward scale of :mod:`.features`)."""
    return values / np.array([max(float(i.prize.max()), 1e-12) if i.num_targets else 1.0 for i in instances])


def router_pomo_step(router, optimizer, subs: list[Subproblem], views: int, max_grad_norm: float, generator) -> float:
    """One POMO step of Eq. (34) on given sub-problems (the loss of :func:`.train.train_router`); mean reward."""
    device = next(router.parameters()).device
    batch = augment(build_batch([normalise(s) for s in subs]).to(device), views)
    result = router(batch, Sampling(generator))
    reward = result.reward.view(len(subs), views)  # [subs, aug]
    advantage = (reward - reward.mean(1, keepdim=True)).view(-1).float()  # shared baseline R_aug
    loss = -(advantage * result.log_prob).mean()
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(router.parameters(), max_grad_norm)
    optimizer.step()
    return float(reward.mean())


class Teacher:
    """A decode strategy that replays given actions (# [batch, N_max], in decision order), step by step.

    Where an action is masked (-inf) it picks the virtual agent if allowed, else the policy's best action.
    """

    def __init__(self, actions: torch.Tensor) -> None:
        self.actions, self.t = actions, 0

    def select(self, log_probs: torch.Tensor) -> torch.Tensor:
        """The teacher's action of the current step (or its stand-in)."""
        t = min(self.t, self.actions.shape[1] - 1)
        self.t += 1
        action = self.actions[:, t] if self.actions.shape[1] else torch.zeros_like(log_probs[:, 0], dtype=torch.long)
        allowed = torch.isfinite(log_probs.gather(1, action[:, None])).squeeze(1)
        stand_in = torch.where(torch.isfinite(log_probs[:, 0]), 0, log_probs.argmax(1))
        return torch.where(allowed, action, stand_in)


def teacher_labels(missions: list[Instance], router: RoutingPolicy, rng: np.random.Generator) -> list[np.ndarray]:
    """Phase 0's labels: K-Means candidates routed by the router (POMO-8); a target's UAV if served, else -1."""
    from ..planners.allocation import KMeansAllocator

    allocator = KMeansAllocator()
    candidates = [allocator.allocate(m, rng) for m in missions]
    _, plans = routed_objectives(missions, candidates, router, pomo=True)
    labels = []
    for mission, plan in zip(missions, plans, strict=True):
        label = np.full(mission.num_targets, -1, dtype=np.int64)
        for k, route in enumerate(plan):
            label[list(route)] = k
        labels.append(label)
    return labels


def imitation_step(nets: dict, optimizers: dict, config: CactTrainConfig, step: int, device, rank: int = -1) -> float:
    """One Phase 0 step: cross-entropy of the teacher's labels under teacher forcing; returns the mean loss."""
    rng = np.random.default_rng([config.seed, step] + ([rank] if rank >= 0 else []))
    missions = [config.data.draw(rng) for _ in range(config.batch_size)]
    slack = config.candidate_slack
    batch = build_candidate_batch(missions, capacity=slack, range_=slack).to(device)
    if config.teacher == "insertion":
        actions = insertion_actions(batch, config.virtual_agent)
    else:
        with torch.no_grad():
            labels = teacher_labels(missions, nets["router"], rng)
        order = batch.order.cpu().numpy() - 2 * batch.max_uavs  # [batch, N_max] target decided at step t
        decided = np.zeros(order.shape, dtype=np.int64)
        for row, label in enumerate(labels):
            m = len(label)
            decided[row, :m] = label[order[row, :m]] + 1  # -1 (virtual agent) -> action 0
        actions = torch.as_tensor(decided, device=device)
    forced = nets["trained"](batch, Teacher(actions), config.virtual_agent)
    loss = -(forced.log_prob / batch.num_steps.clamp(min=1).to(device)).mean()
    optimizers["allocator"].zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(nets["allocator"].parameters(), config.max_grad_norm)
    optimizers["allocator"].step()
    return float(loss.detach())


def _allocator_step(
    nets: dict, optimizers: dict, config: CactTrainConfig, step: int, device, rank: int = -1
) -> tuple[float, list]:
    """Algorithm 1 lines 16-28 (or line 33 in Phase III); returns mean R and the sampled sub-problems.

    ``nets["trained"]`` is the allocator as it is trained (wrapped for data parallelism or not);
    ``rank`` >= 0 adds the process rank to the step's seed.
    """
    rng = np.random.default_rng([config.seed, step] + ([rank] if rank >= 0 else []))
    lam = config.lam(step)
    missions = [config.data.draw(rng) for _ in range(config.batch_size)]
    slack = config.candidate_slack
    batch = build_candidate_batch(missions, lam, capacity=slack, range_=slack).to(device)
    generator = torch.Generator(device).manual_seed(int(rng.integers(2**62)))
    sampled = nets["trained"](batch, Sampling(generator), config.virtual_agent)  # A* (line 19)
    with torch.no_grad():
        greedy = nets["baseline"](batch, Greedy(), config.virtual_agent)  # A*_bl (line 23)
    env = AllocEnv(batch)
    labels = env.labels(sampled.state.actions) + env.labels(greedy.state.actions)
    scored = [relaxed(m, lam) for m in missions] * 2  # Eq. (35) in the routing too
    values, _ = routed_objectives(scored, labels, nets["router"])  # Solve (lines 21, 25)
    values = _scaled(values, scored).reshape(2, -1)
    advantage = torch.as_tensor(values[0] - values[1], dtype=torch.float32, device=device)
    loss = -(advantage * sampled.log_prob).mean()  # line 27
    optimizers["allocator"].zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(nets["allocator"].parameters(), config.max_grad_norm)
    optimizers["allocator"].step()
    subs = [Subproblem(m, k, np.flatnonzero(lab == k)) for m, lab in zip(missions, labels, strict=False)
            for k in range(m.num_uavs) if (lab == k).any()]  # fmt: skip
    order = rng.permutation(len(subs))[: config.router_batch_size]
    return float(values[0].mean()), [subs[i] for i in order]


@torch.inference_mode()
def validate(
    allocator: AllocatorPolicy,
    router: RoutingPolicy,
    missions: list[Instance],
    device,
    virtual_agent: bool = True,
    candidate_slack: bool = False,
) -> float:
    """Mean scaled J of the greedy allocations (lambda = 1, with or without the virtual agent and the
    candidate slack) routed greedily."""
    allocator.eval()
    batch = build_candidate_batch(missions, capacity=candidate_slack, range_=candidate_slack).to(device)
    labels = AllocEnv(batch).labels(allocator(batch, Greedy(), virtual_agent).state.actions)
    values, _ = routed_objectives(missions, labels, router)
    allocator.train()
    return float(_scaled(values, missions).mean())


def _router(config: CactTrainConfig, device) -> RoutingPolicy:
    if not config.router_weights:
        return RoutingPolicy(PolicyConfig()).to(device)
    path = Path(config.router_weights)
    if not path.is_file():
        raise FileNotFoundError(f"router weights not found: {path} (Phase I: `uavplan train router`, then export).")
    return load_weights(path, device).train()


def _broadcast_flag(flag: bool, device, world: int) -> bool:
    """Process 0's ``flag`` on every process."""
    if world == 1:
        return flag
    tensor = torch.tensor([int(flag)], device=device)
    dist.broadcast(tensor, 0)
    return bool(tensor)


def _log(out_dir: Path, step: int, row: dict | None = None) -> None:
    """Append ``row``; without one, (re)start the log keeping the rows up to ``step``."""
    path = out_dir / LOG
    if row is not None:
        with path.open("a", newline="") as handle:
            csv.DictWriter(handle, CACT_LOG_COLUMNS).writerow(row)
        return
    rows = []
    if step and path.exists():
        with path.open(newline="") as handle:
            rows = [r for r in csv.DictReader(handle) if int(r["step"]) <= step]
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, CACT_LOG_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def train_cact(config: CactTrainConfig, out_dir: str | Path, resume: bool = True, progress: bool = True) -> CactResult:
    """Run (or resume) C-ACT Phases II and III; write ``latest.pt``, ``best.pt``, ``log.csv``, ``config.json``.

    Parameters
    ----------
    config
        The run (:class:`~models.neural.cact_config.CactTrainConfig`).
    out_dir
        Run directory.
    resume
        Continue from ``out_dir/latest.pt`` when it exists (up to ``config.steps``).
    progress
        Show a tqdm progress bar.
    """
    world, rank, device, owns_group = start_process(config.device, config.num_threads)
    out_dir = Path(out_dir)
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    # 1. The networks and optimisers: fresh from the seed (router from Phase I), or the latest checkpoint.
    torch.manual_seed(config.seed)
    allocator = AllocatorPolicy(config.allocator).to(device)
    resuming = resume and (out_dir / LATEST).exists()
    if config.init_allocator and not resuming:  # a resumed run has its weights in the checkpoint
        start = load_start(
            config.init_allocator, load_allocator_weights, config.allocator, "init_allocator", "allocator", device
        )
        allocator.load_state_dict(start.state_dict())
    nets = {"allocator": allocator, "baseline": copy.deepcopy(allocator).eval(), "router": _router(config, device)}
    optimizers = {
        "allocator": torch.optim.Adam(allocator.parameters(), lr=config.lr),
        "router": torch.optim.Adam(nets["router"].parameters(), lr=config.router_lr),
    }
    step, wall_s, best_val = 0, 0.0, -math.inf
    if resuming:
        saved = load_checkpoint(out_dir / LATEST)
        current, defaults = config.to_dict(), CactTrainConfig().to_dict()  # fields newer than the run: defaults
        changed = sorted(
            k for k in current if current[k] != saved.config.get(k, defaults[k]) and k not in _RESUMABLE_CHANGES
        )
        if changed:
            raise ValueError(f"cannot resume: {', '.join(changed)} differ(s) from the checkpoint's config.")
        for name in _SAVED:
            nets[name].load_state_dict(saved.model[name])
        for name, optimizer in optimizers.items():
            optimizer.load_state_dict(saved.optimizer[name])
        torch.set_rng_state(saved.torch_rng)
        step, wall_s, best_val = saved.step, saved.wall_s, saved.best_val
    ids = [device.index] if device.type == "cuda" else None
    nets["trained"] = DistributedDataParallel(allocator, device_ids=ids) if world > 1 else allocator
    trained_router = DistributedDataParallel(nets["router"], device_ids=ids) if world > 1 else nets["router"]
    if rank == 0:
        (out_dir / CONFIG).write_text(json.dumps(config.to_dict(), indent=2) + "\n")
        _log(out_dir, step)
        if config.init_allocator and step == 0:  # what a fine-tuning run started from, for the manifest
            record_init(out_dir, config.init_allocator)
    val_missions = [config.data.draw(np.random.default_rng([config.val_seed, i])) for i in range(config.val_size)]
    info = hardware(device, world)
    router_policy = nets["router"].config_dict()
    bar = tqdm(total=config.steps, initial=step, disable=not (progress and rank == 0), desc="cact", unit="step")
    tic, rewards = time.perf_counter(), []
    # 2. The loop: an allocator step (+ a router step in Phase III), now and then validation and checkpoints.
    while step < config.steps:
        phase = config.phase(step)
        if phase == "0":
            reward, subs = -imitation_step(nets, optimizers, config, step, device, rank if world > 1 else -1), []
        else:
            reward, subs = _allocator_step(nets, optimizers, config, step, device, rank if world > 1 else -1)
        if phase == "III" and subs:  # Phase III, lines 34-36
            seed = int(np.random.default_rng([config.seed, step, 1] + ([rank] if world > 1 else [])).integers(2**62))
            generator = torch.Generator(device).manual_seed(seed)
            router_pomo_step(trained_router, optimizers["router"], subs, config.num_augmentations,
                             config.max_grad_norm, generator)  # fmt: skip
        rewards.append(reward)
        step += 1
        bar.update()
        validating = step % config.val_every == 0 or step == config.steps
        if not (validating or step % config.checkpoint_every == 0):
            continue
        train_reward = mean_over_ranks(float(np.mean(rewards)), device, world)
        rewards = []
        validating_here = validating and rank == 0
        val = (
            validate(allocator, nets["router"], val_missions, device, config.virtual_agent, config.candidate_slack)
            if validating_here
            else None
        )
        improved = _broadcast_flag(val is not None and val > best_val, device, world)
        if improved:  # line 29: the baseline copies an improved allocator (on every process)
            best_val = val if val is not None else best_val
            nets["baseline"].load_state_dict(allocator.state_dict())
        if rank != 0:
            dist.barrier()
            continue
        now = wall_s + time.perf_counter() - tic
        state = Checkpoint(
            step, now, best_val, {k: nets[k].state_dict() for k in _SAVED} | {"router_policy": router_policy},
            {k: v.state_dict() for k, v in optimizers.items()}, torch.get_rng_state(), config.to_dict(), info,
        )  # fmt: skip
        if improved:
            save_checkpoint(out_dir / BEST, state)
        save_checkpoint(out_dir / LATEST, state)
        row = {"step": step, "phase": config.phase(step - 1), "lam": f"{config.lam(step - 1):.4f}",
               "train_reward": f"{train_reward:.6f}", "val_reward": "" if val is None else f"{val:.6f}",
               "wall_s": f"{now:.1f}"}  # fmt: skip
        _log(out_dir, step, row)
        bar.set_postfix(train=row["train_reward"], val=row["val_reward"] or "-")
        if world > 1:
            dist.barrier()
    bar.close()
    wall_s += time.perf_counter() - tic
    if owns_group:
        dist.destroy_process_group()
    return CactResult(step, best_val, wall_s, out_dir, allocator, nets["router"])


def export_cact(run_dir: str | Path, allocator_weights: str | Path, router_weights: str | Path | None = None,
                which: str = "best") -> Path:  # fmt: skip
    """Write a run's allocator (and, if asked, its Phase III router) as shipped weights plus a manifest.

    The manifest beside the allocator weights (:func:`.checkpoint.manifest_path`)
    holds the config, seed, data distribution, steps, wall time, hardware, the
    validation curve of ``log.csv``, the best validation score and the sha256
    of each file written. Returns the manifest's path.
    """
    if which not in ("best", "latest"):
        raise ValueError("which must be 'best' or 'latest'.")
    run_dir = Path(run_dir)
    saved = load_checkpoint(run_dir / (BEST if which == "best" else LATEST))
    config = CactTrainConfig.from_dict(CactTrainConfig().to_dict() | saved.config)  # older runs: new fields default
    allocator = AllocatorPolicy(config.allocator)
    allocator.load_state_dict(saved.model["allocator"])
    written = {"allocator": save_allocator_weights(allocator, allocator_weights)}
    if router_weights is not None:
        router = RoutingPolicy(PolicyConfig(**saved.model["router_policy"]))
        router.load_state_dict(saved.model["router"])
        written["router"] = save_weights(router, router_weights)
    with (run_dir / LOG).open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    manifest = {
        "weights": {k: p.name for k, p in written.items()},
        "sha256": {k: hashlib.sha256(p.read_bytes()).hexdigest() for k, p in written.items()},
        "checkpoint": which,
        "config": config.to_dict(),
        "seed": config.seed,
        "data_distribution": config.to_dict()["data"],
        "steps": saved.step,
        "wall_s": round(saved.wall_s, 1),
        "hardware": saved.hardware,
        "validation_curve": [
            {"step": int(r["step"]), "val_reward": float(r["val_reward"])} for r in rows if r["val_reward"]
        ],
        "final_metrics": {
            "best_val_reward": saved.best_val,
            "val_size": config.val_size,
            "val_seed": config.val_seed,
            "reward": "J of Eq. (1) / largest prize; greedy allocation (lambda = 1), greedy routing",
        },
    }
    if (init := read_init(run_dir)) is not None:
        manifest["init_allocator"] = init
    path = manifest_path(written["allocator"])
    path.write_text(json.dumps(manifest, indent=2) + "\n")
    return path
