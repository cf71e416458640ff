"""Routing sub-problems and their scale-free tensor form (Section 4.1, Eq. (11)).

A *sub-problem* is one UAV k of an instance with a set of candidate targets
N_k (Section 4.3). Before it reaches the network it is moved into a
normalised frame, so that one trained model serves instances of any scale:

* **coordinates**: every point of the sub-problem (its targets, the UAV's
  start base and its end base) is translated by the smallest x and y and
  divided by one scale factor s, the larger side of their bounding box:
  ``x' = (x - offset) / s``. The points then lie in the unit square with
  one side spanning [0, 1]; distances become ``d' = d / s`` (the paper's
  Min-Max scaling, Section 4.1, but with one factor for both axes so that
  distances stay Euclidean).
* **range**: in the same frame, ``L' = L_k / s``.
* **demands**: relative to the UAV's capacity, ``q' = q_i / Q_k``, so the
  capacity is 1; an unbounded capacity (``inf``) gives ``q' = 0``.
* **prizes**: relative to the largest candidate prize P, ``p' = p_i / P``.
* **objective**: the sub-problem's objective ``prize - alpha * length``
  (Eq. (1) for one UAV) divided by P is, in the new frame,
  ``sum p' - alpha' * length'`` with ``alpha' = alpha * s / P``. Training
  rewards and POMO's choice of the best rollout use exactly this, so they
  rank routes as the real objective does.

The policy sees coordinates, prizes, demands, the remaining capacity and the
remaining range in this frame, never alpha (as in the paper's Eq. (25)):
translating an instance, or scaling its coordinates and ranges by one factor,
leaves the normalised sub-problem (and so the route) unchanged.

Tensor layout of a :class:`SubproblemBatch` with ``n = 2 + m_max`` nodes:
node 0 is the end base (action 0 ends the route), node 1 the start base,
nodes 2..m+1 the sub-problem's targets in the order given, then padding.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch

from ..problem import Instance
from .batch import TensorBatch

__all__ = ["END", "FIRST_TARGET", "START", "Frame", "Subproblem", "SubproblemBatch", "build_batch", "normalise"]

#: Node index of the end base (action 0: end the route).
END = 0
#: Node index of the start base (never selectable).
START = 1
#: Node index of the first target.
FIRST_TARGET = 2


@dataclass(frozen=True, eq=False)
class Subproblem:
    """UAV ``uav`` of ``instance`` with candidate targets ``targets`` (distinct indices)."""

    instance: Instance
    uav: int
    targets: np.ndarray

    def __post_init__(self) -> None:
        targets = np.asarray(self.targets, dtype=np.int64).reshape(-1)
        if len(np.unique(targets)) != len(targets):
            raise ValueError("targets must be distinct.")
        if targets.size and (targets.min() < 0 or targets.max() >= self.instance.num_targets):
            raise ValueError(f"targets must lie in 0..{self.instance.num_targets - 1}.")
        if not 0 <= self.uav < self.instance.num_uavs:
            raise ValueError(f"uav must lie in 0..{self.instance.num_uavs - 1}.")
        targets.setflags(write=False)
        object.__setattr__(self, "targets", targets)


@dataclass(frozen=True)
class Frame:
    """The normalised frame of one sub-problem: ``x' = (x - offset) / scale``, ``p' = p / prize_scale``."""

    offset: tuple[float, float]
    scale: float
    prize_scale: float


@dataclass(frozen=True)
class NormalisedSubproblem:
    """One sub-problem in its normalised frame (numpy, float64)."""

    xy: np.ndarray  # [m + 2, 2]: end base, start base, targets
    prize: np.ndarray  # [m + 2], 0 at the bases
    demand: np.ndarray  # [m + 2], 0 at the bases
    range: float
    alpha: float
    frame: Frame


def normalise(sub: Subproblem) -> NormalisedSubproblem:
    """The sub-problem in its normalised frame (see the module docstring)."""
    inst, k, idx = sub.instance, sub.uav, sub.targets
    points = np.concatenate([inst.end[k][None], inst.start[k][None], inst.xy[idx]])  # [m + 2, 2]
    offset = points.min(0)
    extent = float((points.max(0) - offset).max())
    scale = extent if extent > 0 else 1.0
    prize = inst.prize[idx]
    top = float(prize.max()) if prize.size else 0.0
    prize_scale = top if top > 0 else 1.0
    capacity = float(inst.capacity[k])
    demand = np.zeros(len(idx)) if np.isinf(capacity) else inst.demand[idx] / capacity
    return NormalisedSubproblem(
        xy=(points - offset) / scale,
        prize=np.concatenate([[0.0, 0.0], prize / prize_scale]),
        demand=np.concatenate([[0.0, 0.0], demand]),
        range=float(inst.range[k]) / scale,
        alpha=inst.alpha * scale / prize_scale,
        frame=Frame((float(offset[0]), float(offset[1])), scale, prize_scale),
    )


@dataclass(frozen=True)
class SubproblemBatch(TensorBatch):
    """Sub-problems padded to one node count ``n``, as float64 tensors (float32 goes to the network only)."""

    xy: torch.Tensor  # [batch, n, 2] normalised coordinates
    prize: torch.Tensor  # [batch, n] p', 0 at bases and padding
    demand: torch.Tensor  # [batch, n] q', 0 at bases and padding
    range: torch.Tensor  # [batch] L'
    alpha: torch.Tensor  # [batch] alpha'
    valid: torch.Tensor  # [batch, n] bool, False on padding

    @property
    def num_nodes(self) -> int:
        """n = 2 + the largest target count."""
        return self.xy.shape[1]

    def repeat(self, times: int) -> SubproblemBatch:
        """Each sub-problem ``times`` times in a row: row ``b * times + a`` is copy a of sub-problem b."""
        return self.map(lambda tensor: tensor.repeat_interleave(times, 0))

    def with_xy(self, xy: torch.Tensor) -> SubproblemBatch:
        """The same batch with other coordinates (an augmentation)."""
        return replace(self, xy=xy)

    def node_features(self) -> torch.Tensor:
        """r_i = (x, y, p, q) of Eq. (11) for every node, float32; # [batch, n, 4]."""
        return torch.cat([self.xy, self.prize[..., None], self.demand[..., None]], -1).float()


def build_batch(subs: Sequence[NormalisedSubproblem]) -> SubproblemBatch:
    """Pad normalised sub-problems of different sizes into one :class:`SubproblemBatch` (CPU)."""
    if not subs:
        raise ValueError("a batch needs at least one sub-problem.")
    n = max(len(s.xy) for s in subs)
    b = len(subs)
    xy = np.zeros((b, n, 2))
    prize = np.zeros((b, n))
    demand = np.zeros((b, n))
    valid = np.zeros((b, n), dtype=bool)
    for row, sub in enumerate(subs):
        size = len(sub.xy)
        xy[row, :size], prize[row, :size], demand[row, :size] = sub.xy, sub.prize, sub.demand
        valid[row, :size] = True
    return SubproblemBatch(
        xy=torch.from_numpy(xy),
        prize=torch.from_numpy(prize),
        demand=torch.from_numpy(demand),
        range=torch.tensor([s.range for s in subs], dtype=torch.float64),
        alpha=torch.tensor([s.alpha for s in subs], dtype=torch.float64),
        valid=torch.from_numpy(valid),
    )
