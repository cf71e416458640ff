"""The allocation policy pi_theta: encoder and fleet-state-aware decoder (Section 4.2, Eq. (19)-(24)).

* Embedding: targets by ``W_n (x, y, p', q') + b_n``, start and end bases by
  their own linear maps of (x, y) (as the router's Eq. (12)-(13)).
* Encoder: the router's encoder layer (:class:`.policy.EncoderLayer`, Eq.
  (14)-(18)), N_L = 3 layers, M = 8 heads, d_model 128 by default.
* Decoder, at step t for target i_t: per UAV the fleet-state embedding
  ``e_k = W_u [h_prev,k; Q_k; L_k; Delta Q_k; Delta L_k] + b_u`` (Eq. (19)),
  with h_prev,k the embedding of UAV k's last assigned target (its start base
  before the first), a learned token e_{K+1} for the virtual agent, scores
  ``u_tk = C tanh((h_i W_Q)(e_k W_K)^T / sqrt(d))`` (Eq. (20), C = 10), the
  mask of :meth:`.alloc_env.AllocEnv.observe` (Eq. (21)-(23)) and a softmax
  (Eq. (24)).

UAVs are a *set* of embeddings scored one by one: there is no K-sized layer,
so one network serves any fleet size. Because ``e_k W_K`` is linear in
``[h_prev,k; features]``, the decoder precomputes ``H W_u,h^T W_K^T`` once
per mission and each step only gathers rows and adds a 4-feature term.
The policy knows no loss; :func:`allocation_rollout` is the one decode loop.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import torch
from torch import nn

from .alloc_env import AllocBatch, AllocEnv, AllocState, Observation
from .checkpoint import load_policy_file, save_policy
from .config import PolicyConfig
from .decode import DecodeStrategy
from .device import resolve_device
from .policy import EncoderLayer

__all__ = [
    "DEFAULT_ALLOCATOR_WEIGHTS",
    "AllocEncoded",
    "AllocRollout",
    "AllocatorPolicy",
    "allocation_rollout",
    "load_allocator",
    "load_allocator_weights",
    "save_allocator_weights",
]

#: The shipped allocator weights: ``weights/allocator.pt`` at the repository root.
DEFAULT_ALLOCATOR_WEIGHTS = Path(__file__).resolve().parents[2] / "weights" / "allocator.pt"
#: Version tag of the allocator weights file.
ALLOCATOR_FORMAT = "uavplan-allocator-v1"


@dataclass(frozen=True)
class AllocEncoded:
    """What the decoder reuses at every step of one batch."""

    query: torch.Tensor  # [batch, n, d] h_i W_Q of Eq. (20)
    node_key: torch.Tensor  # [batch, n, d] (W_u,h h_j) W_K: the h_prev part of e_k W_K
    feature_key: torch.Tensor  # [4, d] W_u,f^T W_K^T: the (Q, L, dQ, dL) part
    bias_key: torch.Tensor  # [d] b_u W_K^T
    virtual_key: torch.Tensor  # [d] e_{K+1} W_K^T

    def expand(self, rows: int) -> AllocEncoded:
        """A one-mission encoding seen as ``rows`` rows (views)."""
        return AllocEncoded(
            self.query.expand(rows, -1, -1), self.node_key.expand(rows, -1, -1),
            self.feature_key, self.bias_key, self.virtual_key,
        )  # fmt: skip


class AllocatorPolicy(nn.Module):
    """pi_theta: attention encoder over bases and targets, fleet-state decoder (Section 4.2)."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        d = config.d_model
        self.config = config
        self.target_embedding = nn.Linear(4, d)
        self.start_embedding = nn.Linear(2, d)
        self.end_embedding = nn.Linear(2, d)
        self.layers = nn.ModuleList(EncoderLayer(config) for _ in range(config.num_layers))
        self.fleet = nn.Linear(d + 4, d)  # W_u, b_u of Eq. (19)
        self.virtual = nn.Parameter(torch.randn(d) / math.sqrt(d))  # e_{K+1}
        self.query = nn.Linear(d, d, bias=False)  # W_Q^up of Eq. (20)
        self.key = nn.Linear(d, d, bias=False)  # W_K^up of Eq. (20)

    def config_dict(self) -> dict:
        """The architecture as a plain dict (stored beside the weights)."""
        return asdict(self.config)

    def encode(self, batch: AllocBatch) -> AllocEncoded:
        """H^(N_L) of all nodes and the projections the decoder reuses."""
        k = batch.max_uavs
        features = torch.cat([batch.xy, batch.prize[..., None], batch.demand[..., None]], -1).float()  # [b, n, 4]
        h = torch.cat([
            self.start_embedding(features[:, :k, :2]), self.end_embedding(features[:, k : 2 * k, :2]),
            self.target_embedding(features[:, 2 * k :]),
        ], 1)  # [batch, n, d]  # fmt: skip
        key_valid = batch.valid[:, None, None, :]  # [batch, 1, 1, n]
        for layer in self.layers:
            h = layer(h, key_valid)
        d = self.config.d_model
        w_h, w_f = self.fleet.weight[:, :d], self.fleet.weight[:, d:]  # [d, d], [d, 4]
        return AllocEncoded(
            query=self.query(h),
            node_key=self.key(h @ w_h.T),
            feature_key=self.key(w_f.T),
            bias_key=self.key(self.fleet.bias),
            virtual_key=self.key(self.virtual),
        )

    def log_probs(self, encoded: AllocEncoded, batch: AllocBatch, state: AllocState, obs: Observation) -> torch.Tensor:
        """log p(y_{i_t} = k | s_t) over [virtual, UAV 0..K_max-1], -inf where masked; # [batch, K_max + 1]."""
        b = state.step.shape[0]
        rows = torch.arange(b, device=state.step.device)
        cap = self.config.range_cap
        fleet = torch.stack([batch.capacity, batch.range, state.load_left, state.range_left], -1)  # [b, K, 4]
        fleet = fleet.clamp(min=0.0, max=cap).to(encoded.query.dtype)
        query = encoded.query[rows, obs.node]  # [batch, d]
        keys = encoded.node_key[rows[:, None], state.position] + fleet @ encoded.feature_key + encoded.bias_key
        keys = torch.cat([encoded.virtual_key.expand(b, 1, -1), keys], 1)  # [batch, K + 1, d]
        score = (keys @ query[:, :, None]).squeeze(-1) / math.sqrt(self.config.d_model)  # [batch, K + 1]
        logits = self.config.tanh_clip * torch.tanh(score)  # Eq. (20)
        return torch.log_softmax(logits.masked_fill(~obs.mask, float("-inf")), -1)  # Eq. (23)-(24)

    def forward(self, batch: AllocBatch, strategy: DecodeStrategy, virtual_agent: bool = True) -> AllocRollout:
        """Allocate every mission of ``batch`` with ``strategy`` (:func:`allocation_rollout`)."""
        return allocation_rollout(self, batch, strategy, virtual_agent=virtual_agent)


class AllocRollout(NamedTuple):
    """One allocation per row."""

    state: AllocState  # the final state; ``state.actions`` # [batch, N_max] holds the decisions
    log_prob: torch.Tensor  # [batch] log pi_theta(A | s), summed over the decided steps
    first_log_probs: torch.Tensor | None  # [batch, K_max + 1] the first step's distribution (MCTS priors)


def allocation_rollout(
    policy: AllocatorPolicy,
    batch: AllocBatch,
    strategy: DecodeStrategy,
    state: AllocState | None = None,
    encoded: AllocEncoded | None = None,
    virtual_agent: bool = True,
) -> AllocRollout:
    """Decide every remaining target of every row, from ``state`` (default: the start).

    Each step: (1) observe target i_t and the mask, (2) score the UAVs,
    (3) let the strategy pick, (4) add the log-probability of live rows,
    (5) advance the fleet state. Rows may start at different steps (MCTS
    leaves); the loop stops when every row is done.
    """
    env = AllocEnv(batch, virtual_agent)
    encoded = policy.encode(batch) if encoded is None else encoded
    state = env.reset() if state is None else state
    log_prob = torch.zeros(batch.size, device=batch.xy.device)
    first = None
    while True:
        obs = env.observe(state)
        log_probs = policy.log_probs(encoded, batch, state, obs)  # [batch, K_max + 1]
        first = log_probs if first is None else first
        if not bool(obs.live.any()):
            break
        action = strategy.select(log_probs)  # [batch]
        picked = log_probs.gather(1, action[:, None]).squeeze(1)
        log_prob = log_prob + torch.where(obs.live, picked, 0.0)
        state = env.step(state, obs, action)
    return AllocRollout(state, log_prob, first)


def save_allocator_weights(policy: AllocatorPolicy, path: str | Path) -> Path:
    """Write the allocator's architecture and parameters to ``path`` (``torch.load(weights_only=True)``)."""
    return save_policy(policy, path, ALLOCATOR_FORMAT)


def load_allocator_weights(path: str | Path, device: torch.device | str = "cpu") -> AllocatorPolicy:
    """An :class:`AllocatorPolicy` in eval mode from a file of :func:`save_allocator_weights`."""
    return load_policy_file(path, AllocatorPolicy, ALLOCATOR_FORMAT, "an allocator", device)


@lru_cache(maxsize=4)
def _cached(path: str, mtime_ns: int, device: str) -> AllocatorPolicy:
    return load_allocator_weights(path, device)


def load_allocator(weights: str | Path | None = None, device: str = "auto") -> AllocatorPolicy:
    """The allocator in ``weights`` (default :data:`DEFAULT_ALLOCATOR_WEIGHTS`), loaded once per process."""
    path = Path(weights) if weights is not None else DEFAULT_ALLOCATOR_WEIGHTS
    if not path.is_file():
        raise FileNotFoundError(f"allocator weights not found: {path} (train with `uavplan train cact`).")
    path = path.resolve()
    return _cached(str(path), path.stat().st_mtime_ns, str(resolve_device(device)))
