"""Validated parameters of C-ACT training (Section 4.5, Algorithm 1), 1:1 with ``configs/cact*.json``.

A file holds one :class:`CactTrainConfig`: its scalar fields at the top
level, the allocator's architecture (:class:`~.config.PolicyConfig`) under
``"allocator"`` and the mission distribution (:class:`MissionConfig`) under
``"data"``. An unknown or missing key is an error.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..generate import DISTRIBUTIONS, GeneratorConfig, generate
from ..problem import Instance
from .config import DEVICES, PolicyConfig, _check_range, build_nested

__all__ = ["TEACHERS", "CactTrainConfig", "MissionConfig", "load_cact_config"]

#: Phase 0 teachers (:func:`.cact.imitation_step`).
TEACHERS = ("kmeans", "insertion")


@dataclass(frozen=True)
class MissionConfig:
    """The training missions: the paper's distribution (Section 5.1) with N and K drawn per mission.

    Parameters
    ----------
    num_targets, num_uavs
        Inclusive ranges of N and K (one allocator serves any K).
    distribution
        ``uniform`` or ``clustered`` (:mod:`models.generate`).
    demand, prize, capacity, range
        Uniform ranges of q, p, Q and L.
    alpha, beta
        Weights of distance and balance in J (Eq. (1)).
    """

    num_targets: tuple[int, int] = (20, 100)
    num_uavs: tuple[int, int] = (3, 6)
    distribution: str = "uniform"
    demand: tuple[float, float] = (0.05, 0.15)
    prize: tuple[float, float] = (0.5, 1.5)
    capacity: tuple[float, float] = (1.2, 2.4)
    range: tuple[float, float] = (1.5, 2.5)
    alpha: float = 0.01
    beta: float = 0.1

    def __post_init__(self) -> None:
        for name in ("num_targets", "num_uavs"):
            lo, hi = (int(v) for v in getattr(self, name))
            if not 1 <= lo <= hi:
                raise ValueError(f"{name} must be a range 1 <= low <= high.")
            object.__setattr__(self, name, (lo, hi))
        for name in ("demand", "prize", "capacity", "range"):
            object.__setattr__(self, name, _check_range(name, getattr(self, name)))
        if self.capacity[0] <= 0:
            raise ValueError("capacity must be positive.")
        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}.")
        if not all(math.isfinite(v) and v >= 0 for v in (self.alpha, self.beta)):
            raise ValueError("alpha and beta must be finite and >= 0.")

    def draw(self, rng: np.random.Generator) -> Instance:
        """One mission: N ~ U{num_targets}, K ~ U{num_uavs}, the rest by :func:`models.generate.generate`."""
        n = int(rng.integers(self.num_targets[0], self.num_targets[1] + 1))
        k = int(rng.integers(self.num_uavs[0], self.num_uavs[1] + 1))
        config = GeneratorConfig(
            num_targets=n, num_uavs=k, distribution=self.distribution, demand=self.demand, prize=self.prize,
            capacity=self.capacity, range=self.range, alpha=self.alpha, beta=self.beta,
        )  # fmt: skip
        return generate(config, rng)


@dataclass(frozen=True)
class CactTrainConfig:
    """C-ACT: Phase II (allocator, curriculum) then Phase III (alternating allocator / router), Algorithm 1.

    Parameters
    ----------
    allocator, data
        The allocator's architecture and the training missions.
    router_weights
        Phase I's router (``uavplan train router`` + export). ``""``: a fresh,
        randomly initialised router (smoke tests only).
    phase0_steps
        Optimiser steps of an imitation warm start before Phase II (not in the
        paper; 0 skips it): the allocator learns the allocation of a classical
        ``teacher`` by cross-entropy (:func:`.cact.imitation_step`).
    phase2_steps, phase3_steps
        Optimiser steps of Phase II (lines 15-30) and Phase III (lines 32-37);
        lambda anneals over the Phase II steps.
    batch_size
        Missions per allocator step.
    router_batch_size
        Sub-problems per Phase III router step, drawn from the step's sampled allocations.
    num_augmentations
        N_aug of the router's POMO step (Eq. (34)).
    lr, router_lr, max_grad_norm
        Adam learning rates (allocator, router) and the gradient-norm clip.
    lambda_start, lambda_end
        Curriculum factors of Eq. (35) (cosine schedule, Algorithm 1 line 16).
    curriculum
        ``False``: lambda = 1 throughout (the ablation).
    virtual_agent
        ``False``: the virtual agent only where no UAV is feasible (the ablation).
    candidate_slack
        Allocate under the learned planners' candidate slack (capacities and ranges times the
        mission's capacity pressure when above 1, :func:`.alloc_env.build_candidate_batch`),
        in training and validation: train as ``greedy+trans`` and ``mcts+trans`` allocate.
    teacher
        Phase 0's teacher: ``kmeans`` (K-Means candidates kept where the router serves them)
        or ``insertion`` (the environment's cheapest-insertion policy).
    init_allocator
        Start the allocator (and its baseline) from these weights instead of the seed's
        random ones (fine-tuning; ``""``: from scratch). Its architecture must match ``allocator``.
    val_size, val_seed, val_every
        Fixed validation missions (greedy allocation, lambda = 1) and how often (steps) they are scored.
    checkpoint_every
        Steps between ``latest.pt`` checkpoints.
    seed, device, num_threads
        Seed of weights, data and sampling; ``auto``/``cpu``/``cuda``; torch threads (0: default).
    """

    allocator: PolicyConfig = field(default_factory=PolicyConfig)
    data: MissionConfig = field(default_factory=MissionConfig)
    router_weights: str = "weights/router.pt"
    phase0_steps: int = 0
    phase2_steps: int = 1000
    phase3_steps: int = 500
    batch_size: int = 32
    router_batch_size: int = 64
    num_augmentations: int = 8
    lr: float = 1e-4
    router_lr: float = 1e-5
    max_grad_norm: float = 1.0
    lambda_start: float = 1.4
    lambda_end: float = 1.0
    curriculum: bool = True
    virtual_agent: bool = True
    candidate_slack: bool = False
    init_allocator: str = ""
    teacher: str = "kmeans"
    val_size: int = 64
    val_seed: int = 2026
    val_every: int = 50
    checkpoint_every: int = 10
    seed: int = 0
    device: str = "auto"
    num_threads: int = 0

    def __post_init__(self) -> None:
        for name in ("batch_size", "router_batch_size", "val_size", "val_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be positive.")
        if min(self.phase0_steps, self.phase2_steps, self.phase3_steps) < 0 or self.steps < 1:
            raise ValueError("phase0_steps, phase2_steps and phase3_steps must be >= 0 and not all 0.")
        if not 1 <= self.num_augmentations <= 8:
            raise ValueError("num_augmentations must lie in 1..8.")
        if not (self.lr > 0 and self.router_lr > 0 and self.max_grad_norm > 0):
            raise ValueError("lr, router_lr and max_grad_norm must be positive.")
        if not 1.0 <= self.lambda_end <= self.lambda_start:
            raise ValueError("lambda_start and lambda_end must satisfy 1 <= lambda_end <= lambda_start.")
        if self.seed < 0 or self.val_seed < 0 or self.num_threads < 0:
            raise ValueError("seed, val_seed and num_threads must be >= 0.")
        if self.teacher not in TEACHERS:
            raise ValueError(f"teacher must be one of {', '.join(TEACHERS)}.")
        if self.device not in DEVICES:
            raise ValueError(f"device must be one of {', '.join(DEVICES)}.")

    @property
    def steps(self) -> int:
        """Steps of all phases together."""
        return self.phase0_steps + self.phase2_steps + self.phase3_steps

    def phase(self, step: int) -> str:
        """``"0"`` (imitation), ``"II"`` or ``"III"``: the phase of step ``step`` (0-based)."""
        if step < self.phase0_steps:
            return "0"
        return "II" if step < self.phase0_steps + self.phase2_steps else "III"

    def lam(self, step: int) -> float:
        """lambda of step ``step`` (0-based): Algorithm 1 line 16 over Phase II, else 1 (Phases 0 and III)."""
        step -= self.phase0_steps
        if not self.curriculum or not 0 <= step < self.phase2_steps:
            return 1.0
        span = max(self.phase2_steps - 1, 1)
        return self.lambda_end + 0.5 * (self.lambda_start - self.lambda_end) * (1 + math.cos(math.pi * step / span))

    def to_dict(self) -> dict:
        """The JSON form (nested ``allocator`` and ``data`` objects, ranges as lists)."""
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_dict(cls, raw: dict) -> CactTrainConfig:
        """The config from its JSON form; unknown or missing keys raise ``ValueError``."""
        return build_nested(cls, raw, {"allocator": PolicyConfig, "data": MissionConfig})


def load_cact_config(path: str | Path) -> CactTrainConfig:
    """Read a :class:`CactTrainConfig` from a JSON file (e.g. ``configs/cact.json``)."""
    try:
        raw = json.loads(Path(path).read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(raw, dict):
        raise ValueError(f"{path} must hold a JSON object.")
    return CactTrainConfig.from_dict(raw)
