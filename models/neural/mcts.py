"""MCTS over the sequential assignment decisions, guided by the allocator (Section 4.4, Eq. (30)-(33)).

A tree node is a partial allocation s_t (the first t targets of the fixed
order decided); an edge is an action a in {virtual, UAV 0..K-1}. Each
simulation (1) descends by PUCT (Eq. (30)),

    a* = argmax_a Q^(s, a) + c_puct P(a | s) sqrt(n(s)) / (1 + n(s, a)),

with priors P from pi_theta and Q^ min-max normalised over every value seen
so far (unvisited edges take the node's own value, sqrt(n(s)) is read as
sqrt(max(n(s), 1)) so that the first choice follows the prior); (2) expands
the leaf with pi_theta's distribution (masked by Eq. (21)); (3) evaluates it
as J (Eq. (1)) of the leaf completed greedily by pi_theta and routed by the
scorer's router (its greedy rollout, Eq. (31), or POMO-8, the default of
``mcts+trans``); (4) backs the value up (Eq. (32)).
Leaves are evaluated ``leaf_batch`` at a time (virtual loss: a pending visit
counts as the worst value seen), in one allocator rollout and one routing
call; routes are cached per (UAV, target set) (:class:`.alloc_reward.AllocationScorer`).
A child along the greedy action of an expanded node inherits its greedy
completion, so it costs one decoder step, not a rollout.

After ``simulations`` per step the root's action is drawn from
``pi_mcts(a) ~ n(s, a)^(1/tau)`` (Eq. (33); tau = 0: the most visited) and the
subtree is kept. The search follows a linear schedule (after step t it may
have used (t + 1) / H of its budget, H the steps up to the last target the
root's greedy completion gives a UAV; what a step leaves unused carries over)
and never starts a batch it does not expect to finish (a batch's cost is
estimated in proportion to the targets left to decide; before the first batch
from the root's own expansion, and when even that low estimate exceeds the time
left no batch runs at all); when the deadline passes, the current root's greedy
completion (already known) finishes the allocation, so a search always returns a
complete allocation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from ..planners.base import Deadline
from ..problem import Instance
from .alloc_env import VIRTUAL, AllocEnv, AllocState, build_candidate_batch
from .alloc_reward import AllocationScorer
from .allocator import AllocatorPolicy, allocation_rollout
from .decode import Greedy

__all__ = ["MCTSConfig", "SearchResult", "search_allocation"]


@dataclass(frozen=True)
class MCTSConfig:
    """Search parameters (Section 4.4).

    Parameters
    ----------
    simulations
        New simulations per assignment step (default 80).
    c_puct
        Exploration weight of Eq. (30) (default 1.0).
    tau
        Temperature of Eq. (33); 0 takes the most visited action (ties: the higher prior).
    leaf_batch
        Leaves evaluated per batched allocator rollout and routing call.
    keep_best
        Return the best allocation any simulation evaluated when it beats the committed one.
    capacity_slack, range_slack
        Let the allocator see every capacity (and range) times the mission's capacity pressure
        (total demand / total capacity, when above 1), so that each UAV gets candidates and the
        router picks what it serves (:func:`.alloc_env.build_candidate_batch`).
    virtual_agent
        ``False``: the virtual agent only where no UAV is feasible (the no-virtual-agent ablation).
    """

    simulations: int = 80
    c_puct: float = 1.0
    tau: float = 0.0
    leaf_batch: int = 8
    keep_best: bool = True
    capacity_slack: bool = False
    range_slack: bool = False
    virtual_agent: bool = True

    def __post_init__(self) -> None:
        if self.simulations < 1 or self.leaf_batch < 1:
            raise ValueError("simulations and leaf_batch must be positive.")
        if not (self.c_puct >= 0 and self.tau >= 0):
            raise ValueError("c_puct and tau must be >= 0.")


@dataclass(frozen=True)
class SearchResult:
    """The allocation found and what the search did."""

    labels: np.ndarray  # [N] 0..K-1, or -1 for the virtual agent
    value: float  # J of the allocation routed greedily
    simulations: int  # simulations run in all
    searched_steps: int  # steps that ran at least one simulation
    routed: int  # sub-problems routed (route-cache misses)


class _Node:
    """A partial allocation: its state, priors, edge statistics and one greedy completion."""

    __slots__ = ("children", "completion", "pending", "prior", "state", "step", "terminal", "valid", "value",
                 "value_sum", "visits")  # fmt: skip

    def __init__(self, state: AllocState, prior: np.ndarray, completion: np.ndarray, value: float, n: int) -> None:
        self.state = state  # batch of one row
        self.step = int(state.step[0])
        self.terminal = self.step >= n
        self.prior = prior  # [A] P(a | s), 0 where masked
        self.valid = prior > 0
        self.completion = completion  # [N_max] actions of the greedy completion of this state
        self.value = value  # J of that completion
        a = len(prior)
        self.visits, self.value_sum, self.pending = np.zeros(a), np.zeros(a), np.zeros(a)
        self.children: dict[int, _Node] = {}


class _Search:
    def __init__(self, instance: Instance, policy: AllocatorPolicy, scorer: AllocationScorer, config: MCTSConfig):
        self.policy, self.scorer, self.config = policy, scorer, config
        self.n = instance.num_targets
        batch = build_candidate_batch([instance], capacity=config.capacity_slack, range_=config.range_slack)
        self.batch = batch.to(next(policy.parameters()).device)
        self.env = AllocEnv(self.batch, config.virtual_agent)
        self.encoded = policy.encode(self.batch)
        self.vmin, self.vmax = np.inf, -np.inf
        self.best: tuple[float, np.ndarray] = (-np.inf, np.zeros(0, dtype=np.int64))
        self.simulations = 0

    # -- expansion and evaluation ------------------------------------------------------
    def _seen(self, value: float, completion: np.ndarray) -> None:
        self.vmin, self.vmax = min(self.vmin, value), max(self.vmax, value)
        if value > self.best[0]:
            self.best = (value, completion)

    def expand(self, states: AllocState) -> list[_Node]:
        """New nodes for ``states`` (# [M] rows): priors, greedy completion and its routed J, batched."""
        m = states.step.shape[0]
        batch = self.batch.expand(m)
        result = allocation_rollout(
            self.policy, batch, Greedy(), states, self.encoded.expand(m), self.config.virtual_agent
        )
        assert result.first_log_probs is not None, "expanded states have a step left"  # internal invariant
        priors = result.first_log_probs.exp().cpu().numpy().astype(float)  # [M, A]
        actions = result.state.actions.cpu().numpy()  # [M, N_max]
        values, _ = self.scorer.score(AllocEnv(batch).labels(result.state.actions))
        nodes = []
        for i in range(m):
            self._seen(float(values[i]), actions[i])
            nodes.append(_Node(states.rows(slice(i, i + 1)), priors[i], actions[i], float(values[i]), self.n))
        return nodes

    def child(self, node: _Node, action: int) -> _Node:
        """The child along ``action``; along the greedy action it inherits the completion (one decoder step)."""
        if action in node.children:
            return node.children[action]
        state = self.env.step(node.state, self.env.observe(node.state), torch.tensor([action]))
        if action == int(node.completion[node.step]):
            obs = self.env.observe(state)
            prior = self.policy.log_probs(self.encoded, self.batch, state, obs).exp()[0].cpu().numpy().astype(float)
            child = _Node(state, prior, node.completion, node.value, self.n)
        else:
            child = self.expand(state)[0]
        node.children[action] = child
        return child

    # -- one batch of simulations -----------------------------------------------------------
    def _puct(self, node: _Node) -> int:
        """argmax of Eq. (30) over the valid actions, with min-max normalised Q and virtual loss."""
        n = node.visits + node.pending
        span = self.vmax - self.vmin
        if span > 0:
            q = (node.value_sum + node.pending * self.vmin) / np.maximum(n, 1.0)
            q = np.where(n > 0, (q - self.vmin) / span, (node.value - self.vmin) / span)
        else:
            q = np.zeros_like(n)
        u = self.config.c_puct * node.prior * np.sqrt(max(n.sum(), 1.0)) / (1.0 + n)
        return int(np.where(node.valid, q + u, -np.inf).argmax())

    @staticmethod
    def _backup(path: list[tuple[_Node, int]], value: float, pending: bool) -> None:
        for node, a in path:  # Eq. (32)
            node.visits[a] += 1
            node.value_sum[a] += value
            node.pending[a] -= pending

    def simulate(self, root: _Node, count: int) -> int:
        """Run ``count`` simulations from ``root``; new leaves off the greedy line are evaluated in one batch."""
        leaves: dict[tuple[int, int], tuple[_Node, int, list]] = {}
        done = 0
        for _ in range(count):
            node: _Node | None = root
            path: list[tuple[_Node, int]] = []
            while node is not None and not node.terminal:  # 1. selection
                a = self._puct(node)
                path.append((node, a))
                if a in node.children:
                    node = node.children[a]
                elif a == int(node.completion[node.step]):
                    node = self.child(node, a)  # cheap: its value is the parent's
                    break
                else:
                    node = None
                    break
            if node is not None:  # greedy-line child or terminal: value known now
                self._backup(path, node.value, False)
                done += 1
                continue
            parent, a = path[-1]  # 2. a leaf to expand: virtual loss until it is evaluated
            for n, b in path:
                n.pending[b] += 1
            leaves.setdefault((id(parent), a), (parent, a, []))[2].append(path)
        if leaves:  # 3. batched expansion and evaluation, 4. backup
            pairs = list(leaves.values())
            parents = AllocState.cat([p.state for p, _, _ in pairs])
            env = AllocEnv(self.batch.expand(len(pairs)), self.config.virtual_agent)
            states = env.step(parents, env.observe(parents), torch.tensor([a for _, a, _ in pairs]))
            for (parent, a, paths), child in zip(pairs, self.expand(states), strict=True):
                parent.children[a] = child
                for path in paths:
                    self._backup(path, child.value, True)
                    done += 1
        self.simulations += done
        return done

    def commit(self, root: _Node, rng: np.random.Generator) -> int:
        """The action of Eq. (33) at the root."""
        visits = np.where(root.valid, root.visits, 0.0)
        if visits.sum() == 0:
            return int(np.where(root.valid, root.prior, -1.0).argmax())
        if self.config.tau == 0:
            return int(np.lexsort((-root.prior, -visits))[0])
        logits = np.where(visits > 0, np.log(np.maximum(visits, 1e-300)), -np.inf) / self.config.tau
        p = np.exp(logits - logits.max())
        return int(rng.choice(len(p), p=p / p.sum()))


#: Share of leaf_batch root expansions taken as a low estimate of one leaf batch's wall time.
_BATCH_SHARE = 0.5


@torch.inference_mode()
def search_allocation(
    instance: Instance,
    policy: AllocatorPolicy,
    scorer: AllocationScorer,
    config: MCTSConfig,
    deadline: Deadline,
    rng: np.random.Generator,
) -> SearchResult:
    """An allocation of ``instance`` by MCTS within ``deadline`` (see the module docstring)."""
    search = _Search(instance, policy, scorer, config)
    env = search.env
    tic = time.perf_counter()
    root = search.expand(env.reset())[0]
    # A leaf batch expands up to leaf_batch nodes as the root was (a rollout over the undecided targets and
    # a routing of every UAV); half of that is a low estimate of its cost. No search when even that does not
    # fit: a batch runs to its end, so one begun too late overruns the limit (thousands of targets).
    searchable = deadline.left() >= _BATCH_SHARE * config.leaf_batch * (time.perf_counter() - tic)
    begin, budget = time.perf_counter(), deadline.left()
    rate = None  # running estimate of one simulation batch's wall time per undecided target
    searched = 0
    # Main loop: search at the root, commit one action, keep the subtree.
    while searchable and not root.terminal and deadline.left() > 0:
        if root.valid.sum() > 1:
            # Linear schedule over the steps still to decide: after step t the search may have used
            # (t + 1) / H of its budget, H = 1 + the last step the root's greedy completion gives a UAV
            # (later targets are all rejected, mostly because the fleet is full). Time a step does not use
            # (a forced choice, or a batch too long for one step's share) carries over.
            uav_steps = np.flatnonzero(root.completion[: search.n] != VIRTUAL)
            horizon = max(int(uav_steps[-1]) + 1 if uav_steps.size else 0, root.step + 1)
            allowed = budget * (root.step + 1) / horizon - (time.perf_counter() - begin)
            tic, sims = time.perf_counter(), 0
            while sims < config.simulations and deadline.left() > 0:
                spent = time.perf_counter() - tic
                left = search.n - root.step  # a batch's rollouts decide the targets left: cost ~ left
                if rate is not None and spent + rate * left > allowed:
                    break  # no batch it cannot finish within the schedule
                t0 = time.perf_counter()
                sims += search.simulate(root, min(config.leaf_batch, config.simulations - sims))
                lap = time.perf_counter() - t0
                rate = lap / left if rate is None else 0.7 * rate + 0.3 * lap / left
            searched += sims > 0
        root = search.child(root, search.commit(root, rng))
    # The root's greedy completion finishes the allocation (all of it, if the root is terminal).
    value, actions = root.value, root.completion
    if config.keep_best and search.best[0] > value:
        value, actions = search.best
    labels = env.labels(torch.as_tensor(actions)[None])[0]
    return SearchResult(labels, float(value), search.simulations, searched, scorer.routed)
