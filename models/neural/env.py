"""The batched routing environment: dynamics, feasibility mask and reward (Sections 3.3 and 4.3).

One UAV builds its route one target at a time. A state holds, for every row
of a :class:`~models.neural.features.SubproblemBatch`, the UAV's position, its
remaining capacity Delta Q and remaining range Delta L, the targets served and
the route's prize and length so far. Everything is a tensor over the batch:
no step loops over sub-problems in Python, and sub-problems of different sizes
share a batch through the ``valid`` mask.

Actions are node indices: 0 ends the route (the UAV flies to its end base),
2.. are targets. The mask m_loc of Eq. (27) allows target j when it is a real,
unserved target, ``q'_j <= Delta Q`` (Eq. (6)) and
``Delta L >= d(current, j) + d(j, end)`` (Eq. (7), so the UAV can always get
home). Action 0 is always allowed. The reward is the sub-problem objective in
the normalised frame, ``sum p' - alpha' * length'`` (Eq. (10) for one UAV).
The state is float64 so the mask agrees with real arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .features import END, START, SubproblemBatch

__all__ = ["RouteState", "RoutingEnv"]


@dataclass(frozen=True)
class RouteState:
    """The dynamic part h_t of the state (Section 3.3), for every row of a batch."""

    current: torch.Tensor  # [batch] long, node index of the UAV's position
    load_left: torch.Tensor  # [batch] Delta Q in units of the capacity (1 at the start)
    range_left: torch.Tensor  # [batch] Delta L in the normalised frame
    served: torch.Tensor  # [batch, n] bool, targets already on the route
    done: torch.Tensor  # [batch] bool, the route has ended
    length: torch.Tensor  # [batch] route length so far (normalised)
    prize: torch.Tensor  # [batch] prize collected so far (normalised)


class RoutingEnv:
    """Vectorised dynamics of one batch of routing sub-problems."""

    def __init__(self, batch: SubproblemBatch) -> None:
        self.batch = batch
        self.rows = torch.arange(batch.size, device=batch.xy.device)  # [batch]
        self.to_end = torch.linalg.vector_norm(batch.xy - batch.xy[:, END : END + 1], dim=-1)  # [batch, n]
        self.is_target = batch.valid.clone()  # [batch, n]
        self.is_target[:, [END, START]] = False

    @property
    def max_steps(self) -> int:
        """Steps after which every route has ended: one per target slot, plus action 0."""
        return self.batch.num_nodes - 1

    def reset(self) -> RouteState:
        """Every UAV at its start base with full capacity and range."""
        b = self.batch
        zeros = torch.zeros(b.size, dtype=b.xy.dtype, device=b.xy.device)
        return RouteState(
            current=torch.full((b.size,), START, dtype=torch.long, device=b.xy.device),
            load_left=zeros + 1.0,
            range_left=b.range.clone(),
            served=torch.zeros_like(b.valid),
            done=torch.zeros(b.size, dtype=torch.bool, device=b.xy.device),
            length=zeros,
            prize=zeros,
        )

    def distance_from(self, current: torch.Tensor) -> torch.Tensor:
        """d(current, j) for every node j; # [batch, n]."""
        here = self.batch.xy[self.rows, current]  # [batch, 2]
        return torch.linalg.vector_norm(self.batch.xy - here[:, None], dim=-1)

    def mask(self, state: RouteState) -> torch.Tensor:
        """m_loc of Eq. (27): the feasible actions; # [batch, n] bool, column 0 always True."""
        step = self.distance_from(state.current)  # [batch, n]
        fits_load = self.batch.demand <= state.load_left[:, None]
        fits_range = step + self.to_end <= state.range_left[:, None]
        mask = self.is_target & ~state.served & fits_load & fits_range & ~state.done[:, None]
        mask[:, END] = True
        return mask

    def step(self, state: RouteState, action: torch.Tensor) -> RouteState:
        """The state after ``action`` (# [batch] long); rows already done stay as they are.

        A target action flies there, serves it and spends its demand and the
        leg's length; action 0 flies home, except from the start base (an
        empty route stays on the ground and has length 0).
        """
        live = ~state.done  # [batch]
        visits = live & (action != END)  # [batch]
        xy = self.batch.xy
        leg = torch.linalg.vector_norm(xy[self.rows, action] - xy[self.rows, state.current], dim=-1)  # [batch]
        flies = visits | (live & (state.current != START))  # ending a non-empty route flies home too
        return RouteState(
            current=torch.where(visits, action, state.current),
            load_left=state.load_left - torch.where(visits, self.batch.demand[self.rows, action], 0.0),
            range_left=state.range_left - torch.where(visits, leg, 0.0),
            served=state.served | (torch.nn.functional.one_hot(action, self.batch.num_nodes).bool() & visits[:, None]),
            done=state.done | (action == END),
            length=state.length + torch.where(flies, leg, 0.0),
            prize=state.prize + torch.where(visits, self.batch.prize[self.rows, action], 0.0),
        )

    def reward(self, state: RouteState) -> torch.Tensor:
        """The sub-problem objective ``prize' - alpha' * length'`` (Eq. (10)); # [batch]."""
        return state.prize - self.batch.alpha * state.length
