"""REINFORCE with a baseline: the loss and the two baselines of the paper, written once.

Both learned levels follow the policy gradient

    grad J = 1/B sum_b grad log pi(a_b) (R(a_b) - b_b),

and differ only in the baseline b:

* the **shared baseline** of POMO (Eq. (34)): b is the mean reward R_aug of
  the N_aug rollouts of the same sub-problem under its symmetries;
* the **greedy-rollout baseline** of C-ACT (Eq. (36)): b is the reward of a
  frozen copy of the policy decoding greedily, copied from the policy when
  its validation score improves (Algorithm 1, line 29).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable

import numpy as np
import torch
from torch import nn

from ..decode import Greedy

__all__ = [
    "RolloutBaseline",
    "clip_and_step",
    "gradient_step",
    "imitation_loss",
    "reinforce_loss",
    "rollout_advantage",
    "shared_baseline",
]


def reinforce_loss(advantage: torch.Tensor, log_prob: torch.Tensor, rollouts: int | None = None) -> torch.Tensor:
    """``-1/rollouts sum advantage * log_prob``: the loss whose gradient is the policy gradient.

    ``advantage`` and ``log_prob`` are # [rollouts] (the advantage carries no
    gradient); ``rollouts`` defaults to their length. A step rolled out in
    chunks passes the step's whole count, so the chunks' gradients sum to the
    gradient of the whole batch.
    """
    weighted = advantage * log_prob
    return -weighted.mean() if rollouts is None else -(weighted.sum() / rollouts)


def imitation_loss(log_prob: torch.Tensor, labels: int) -> torch.Tensor:
    """``-1/labels sum log_prob``: the cross-entropy per label of teacher forcing (the supervised phase).

    ``log_prob`` is # [rows], each row's summed log-probability of its teacher's
    actions under the masked policy; ``labels`` the number of actions over the
    whole step (a step back-propagated in chunks passes the step's count, so
    the chunks' gradients sum to the whole step's).
    """
    return -(log_prob.sum() / labels)


def shared_baseline(reward: torch.Tensor) -> torch.Tensor:
    """POMO's advantage (Eq. (34)): each rollout's reward minus R_aug, the mean over its sub-problem's
    rollouts; # [sub-problems, aug] -> # [sub-problems * aug], float32."""
    return (reward - reward.mean(1, keepdim=True)).view(-1).float()


def rollout_advantage(reward: np.ndarray, baseline: np.ndarray, device: torch.device | str) -> torch.Tensor:
    """C-ACT's advantage (Eq. (36)): R - b of each mission, b the greedy rollout baseline's reward; # [B]."""
    return torch.as_tensor(reward - baseline, dtype=torch.float32, device=device)


class RolloutBaseline:
    """The greedy-rollout baseline of Eq. (36): a frozen copy of ``policy`` that decodes greedily.

    :meth:`update` copies the policy's parameters into it, which Algorithm 1
    (line 29) does when the policy's validation score improves.
    """

    def __init__(self, policy: nn.Module) -> None:
        self.policy = copy.deepcopy(policy).eval()

    @torch.no_grad()
    def __call__(self, batch, *args):
        """The baseline's greedy rollout of ``batch`` (extra ``args`` go to the policy)."""
        return self.policy(batch, Greedy(), *args)

    def update(self, policy: nn.Module) -> None:
        """The baseline becomes a copy of ``policy`` (line 29)."""
        self.policy.load_state_dict(policy.state_dict())

    def state_dict(self) -> dict:
        """The baseline's parameters (for a checkpoint)."""
        return self.policy.state_dict()

    def load_state_dict(self, state: dict) -> None:
        """Restore the parameters of :meth:`state_dict`."""
        self.policy.load_state_dict(state)


def clip_and_step(optimizer: torch.optim.Optimizer, parameters: Iterable[nn.Parameter], max_grad_norm: float) -> None:
    """Clip the gradient norm of ``parameters`` at ``max_grad_norm``, then take the optimiser's step."""
    torch.nn.utils.clip_grad_norm_(parameters, max_grad_norm)
    optimizer.step()


def gradient_step(
    optimizer: torch.optim.Optimizer, loss: torch.Tensor, parameters: Iterable[nn.Parameter], max_grad_norm: float
) -> None:
    """One update: clear the gradients, back-propagate ``loss``, clip, step."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    clip_and_step(optimizer, parameters, max_grad_norm)
