"""The Transformer routing policy pi_phi: embedding, encoder and glimpse decoder (Sections 4.1-4.3).

* Embedding: targets by ``h_i = W_n r_i + b_n`` with r_i = (x, y, p, q)
  (Eq. (11)-(12)); the start and the end base each by their own
  ``h_0 = W_d x_0 + b_d`` (Eq. (13)).
* Encoder: N_L layers of M-head self-attention and a ReLU feed-forward
  sub-layer, each with a residual connection and layer normalisation
  (Eq. (14)-(18)); padding nodes are masked out as keys.
* Decoder: context ``h_c = W_c [h_global; h_last; Delta Q; Delta L]``
  (Eq. (25)), a multi-head glimpse over the feasible nodes (Eq. (26)), and
  single-head logits ``C tanh(q k^T / sqrt(d))`` with infeasible nodes at
  -inf (Eq. (27)).

The policy knows no loss: :meth:`RoutingPolicy.forward` rolls a batch out
with a decoding strategy and returns the rollout (see :mod:`.decode`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch
import torch.nn.functional as F
from torch import nn

from .config import PolicyConfig
from .decode import DecodeStrategy, Rollout, rollout
from .env import RouteState
from .features import END, FIRST_TARGET, START, SubproblemBatch

__all__ = ["EncodedBatch", "RoutingPolicy"]


class EncoderLayer(nn.Module):
    """One encoder layer: H = LN(H + MHA(H)); H = LN(H + FFN(H)) (Eq. (15)-(18))."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        self.heads = config.num_heads
        self.qkv = nn.Linear(config.d_model, 3 * config.d_model, bias=False)  # W^Q, W^K, W^V of Eq. (14)
        self.out = nn.Linear(config.d_model, config.d_model)  # W^O of Eq. (15)
        self.ff = nn.Sequential(
            nn.Linear(config.d_model, config.d_ff), nn.ReLU(), nn.Linear(config.d_ff, config.d_model)
        )  # Eq. (16)
        self.norm_attention = nn.LayerNorm(config.d_model)
        self.norm_ff = nn.LayerNorm(config.d_model)

    def forward(self, h: torch.Tensor, key_valid: torch.Tensor) -> torch.Tensor:
        """``h`` # [batch, n, d]; ``key_valid`` # [batch, 1, 1, n] bool."""
        b, n, d = h.shape
        q, k, v = self.qkv(h).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)  # [b, M, n, d/M]
        attended = F.scaled_dot_product_attention(q, k, v, attn_mask=key_valid)  # [b, M, n, d/M]
        h = self.norm_attention(h + self.out(attended.transpose(1, 2).reshape(b, n, d)))  # Eq. (17)
        return self.norm_ff(h + self.ff(h))  # Eq. (18)


@dataclass(frozen=True)
class EncodedBatch:
    """What the decoder reuses at every step: node embeddings and their projections."""

    nodes: torch.Tensor  # [batch, n, d] H^(N_L)
    graph: torch.Tensor  # [batch, d] h_global, the mean over real nodes
    glimpse_key: torch.Tensor  # [batch, M, d/M, n], transposed and contiguous for the per-step matmul
    glimpse_value: torch.Tensor  # [batch, M, n, d/M], contiguous
    logit_key: torch.Tensor  # [batch, n, d] h_j W^K_lo of Eq. (27)

    def repeat(self, times: int) -> EncodedBatch:
        """Each row ``times`` times in a row, as :meth:`SubproblemBatch.repeat` lays them out."""
        tensors = (getattr(self, f.name) for f in fields(self))
        return EncodedBatch(*(tensor.repeat_interleave(times, 0) for tensor in tensors))


class RoutingPolicy(nn.Module):
    """pi_phi: the attention encoder and the glimpse decoder of Section 4.3."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        d = config.d_model
        self.config = config
        self.target_embedding = nn.Linear(4, d)  # W_n, b_n of Eq. (12)
        self.start_embedding = nn.Linear(2, d)  # W_d, b_d of Eq. (13), start base
        self.end_embedding = nn.Linear(2, d)  # Eq. (13), end base
        self.layers = nn.ModuleList(EncoderLayer(config) for _ in range(config.num_layers))
        self.context = nn.Linear(2 * d + 2, d)  # W_c of Eq. (25)
        self.glimpse_query = nn.Linear(d, d, bias=False)
        self.glimpse_key_value = nn.Linear(d, 2 * d, bias=False)
        self.glimpse_out = nn.Linear(d, d)  # W^O of the glimpse MHA, Eq. (26)
        self.logit_query = nn.Linear(d, d, bias=False)  # W^Q_lo of Eq. (27)
        self.logit_key = nn.Linear(d, d, bias=False)  # W^K_lo of Eq. (27)

    def config_dict(self) -> dict:
        """The architecture as a plain dict (stored beside the weights)."""
        return asdict(self.config)

    # -- encoder -------------------------------------------------------------------
    def embed(self, batch: SubproblemBatch) -> torch.Tensor:
        """H^(0): end base, start base, then targets; # [batch, n, d]."""
        features = batch.node_features()  # [batch, n, 4]
        targets = self.target_embedding(features[:, FIRST_TARGET:])  # [batch, n - 2, d]
        end = self.end_embedding(features[:, END : END + 1, :2])  # [batch, 1, d]
        start = self.start_embedding(features[:, START : START + 1, :2])  # [batch, 1, d]
        return torch.cat([end, start, targets], 1)

    def encode(self, batch: SubproblemBatch) -> EncodedBatch:
        """Run the encoder once per batch and project the keys the decoder needs."""
        h = self.embed(batch)  # [batch, n, d]
        key_valid = batch.valid[:, None, None, :]  # [batch, 1, 1, n]
        for layer in self.layers:
            h = layer(h, key_valid)
        weight = batch.valid.to(h.dtype)[..., None]  # [batch, n, 1]
        graph = (h * weight).sum(1) / weight.sum(1)  # [batch, d]
        b, n, d = h.shape
        heads = self.config.num_heads
        key, value = self.glimpse_key_value(h).view(b, n, 2, heads, d // heads).permute(2, 0, 3, 1, 4)
        return EncodedBatch(h, graph, key.transpose(-1, -2).contiguous(), value.contiguous(), self.logit_key(h))

    # -- decoder -------------------------------------------------------------------
    def log_probs(self, encoded: EncodedBatch, state: RouteState, mask: torch.Tensor) -> torch.Tensor:
        """log pi_phi(j | s_t) over all nodes, -inf where ``mask`` (# [batch, n]) is False; # [batch, n]."""
        b, _, d = encoded.nodes.shape
        heads = self.config.num_heads
        last = encoded.nodes[torch.arange(b, device=mask.device), state.current]  # [batch, d]
        dynamic = torch.stack([state.load_left, state.range_left.clamp(max=self.config.range_cap)], -1)
        context = self.context(torch.cat([encoded.graph, last, dynamic.to(last.dtype)], -1))  # [batch, d] Eq. (25)
        query = self.glimpse_query(context).view(b, heads, 1, d // heads)  # [batch, M, 1, d/M]
        # The glimpse MHA of Eq. (26) over the feasible nodes; written out, as
        # fused attention is slow on CPU for a single query.
        compat = (query @ encoded.glimpse_key) / math.sqrt(d // heads)  # [batch, M, 1, n]
        weights = torch.softmax(compat.masked_fill(~mask[:, None, None, :], float("-inf")), -1)
        glimpse = weights @ encoded.glimpse_value  # [batch, M, 1, d/M]
        g = self.glimpse_out(glimpse.reshape(b, d))  # [batch, d]
        score = (encoded.logit_key @ self.logit_query(g)[:, :, None]).squeeze(-1) / math.sqrt(d)  # [batch, n]
        logits = self.config.tanh_clip * torch.tanh(score)  # Eq. (27)
        return torch.log_softmax(logits.masked_fill(~mask, float("-inf")), -1)

    def forward(self, batch: SubproblemBatch, strategy: DecodeStrategy, starts: int = 1) -> Rollout:
        """Roll every row of ``batch`` out with ``strategy`` from ``starts`` first actions (:func:`.decode.rollout`)."""
        return rollout(self, batch, strategy, starts)
