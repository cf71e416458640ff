"""The neural router's environment, features and augmentations: the spec tests (no training)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.neural.augment import NUM_SYMMETRIES, augment, symmetry
from models.neural.env import RoutingEnv
from models.neural.features import Subproblem, build_batch, normalise
from models.neural.router import decode_routes
from models.problem import Instance, Plan, route_length, violations


def _random_instance(rng: np.random.Generator, n: int, k: int) -> Instance:
    """Targets in a 50 x 20 box, start and end bases anywhere in it, tight to loose capacity and range."""
    box = np.array([50.0, 20.0])
    return Instance(
        depot=rng.uniform(0, 1, 2) * box,
        xy=rng.uniform(0, 1, (n, 2)) * box,
        prize=rng.uniform(0.5, 1.5, n),
        demand=rng.uniform(0.05, 0.15, n),
        capacity=np.where(rng.random(k) < 0.2, np.inf, rng.uniform(0.2, 2.4, k)),
        range=rng.uniform(0.0, 150.0, k),
        start=rng.uniform(0, 1, (k, 2)) * box,
        end=rng.uniform(0, 1, (k, 2)) * box,
    )


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), sizes=st.lists(st.integers(0, 25), min_size=1, max_size=6))
def test_masks_never_allow_an_infeasible_step(seed, sizes):
    """Random feasible actions always give routes that meet capacity and range (models.problem.violations)."""
    rng = np.random.default_rng(seed)
    instance = _random_instance(rng, max(sizes) + 5, 3)
    subs = [Subproblem(instance, int(rng.integers(3)), rng.permutation(instance.num_targets)[:m]) for m in sizes]
    normalised = [normalise(s) for s in subs]
    batch = build_batch(normalised)
    actions = []
    env = RoutingEnv(batch)
    state = env.reset()
    generator = torch.Generator().manual_seed(seed)
    for _ in range(env.max_steps):
        action = torch.multinomial(env.mask(state).double(), 1, generator=generator).squeeze(1)
        actions.append(action)
        state = env.step(state, action)
    assert bool(state.done.all())
    routes = decode_routes(torch.stack(actions, 1), subs)
    for sub, norm, route, length, prize in zip(subs, normalised, routes, state.length, state.prize, strict=True):
        plan = Plan(tuple(route if k == sub.uav else () for k in range(instance.num_uavs)))
        assert violations(instance, plan) == []
        # The environment's length and prize are the real ones in the normalised frame.
        assert float(length) * norm.frame.scale == pytest.approx(route_length(instance, sub.uav, route), abs=1e-9)
        assert float(prize) * norm.frame.prize_scale == pytest.approx(instance.prize[list(route)].sum(), abs=1e-9)


def test_an_unreachable_target_is_masked_and_an_empty_route_has_length_zero():
    """With range 3 from (0, 0) home to (0, 0), a target at (2, 0) (round trip 4) can never be chosen."""
    instance = Instance(depot=[0, 0], xy=[[2.0, 0.0]], prize=[1.0], demand=[0.1], capacity=[1.0], range=[3.0])
    env = RoutingEnv(build_batch([normalise(Subproblem(instance, 0, np.array([0])))]))
    state = env.reset()
    assert env.mask(state).tolist() == [[True, False, False]]  # end, start, the target
    state = env.step(state, torch.tensor([0]))
    assert bool(state.done[0]) and float(state.length[0]) == 0.0


def test_capacity_mask_counts_the_load_already_carried():
    """Capacity 1 and demands 0.6, 0.5: after serving one target the other no longer fits."""
    instance = Instance(
        depot=[0, 0], xy=[[1.0, 0.0], [0.0, 1.0]], prize=[1.0, 1.0], demand=[0.6, 0.5], capacity=[1.0], range=[10.0]
    )
    env = RoutingEnv(build_batch([normalise(Subproblem(instance, 0, np.array([0, 1])))]))
    state = env.step(env.reset(), torch.tensor([2]))  # node 2 = target 0
    assert env.mask(state).tolist() == [[True, False, False, False]]


def test_normalised_frame_of_a_named_subproblem():
    """Targets (2, 1), (6, 3), base (4, 1): offset (2, 1), scale 4; range 8 -> 2; demand 0.5 of capacity 2 -> 0.25."""
    instance = Instance(
        depot=[4, 1], xy=[[2, 1], [6, 3]], prize=[1.0, 4.0], demand=[0.5, 1.0], capacity=[2.0], range=[8.0], alpha=0.1
    )
    norm = normalise(Subproblem(instance, 0, np.array([0, 1])))
    assert norm.frame.offset == (2.0, 1.0) and norm.frame.scale == 4.0 and norm.frame.prize_scale == 4.0
    assert norm.xy.tolist() == [[0.5, 0.0], [0.5, 0.0], [0.0, 0.0], [1.0, 0.5]]  # end, start, targets
    assert norm.demand.tolist() == [0.0, 0.0, 0.25, 0.5]
    assert norm.prize.tolist() == [0.0, 0.0, 0.25, 1.0]
    assert norm.range == 2.0
    assert norm.alpha == pytest.approx(0.1)  # alpha * scale / prize_scale = 0.1 * 4 / 4


def test_unbounded_capacity_means_zero_demand():
    """An infinite capacity turns every demand into 0 (a UAV that never fills)."""
    instance = Instance(depot=[0, 0], xy=[[1, 1]], prize=[1.0], demand=[5.0], capacity=[np.inf], range=[10.0])
    assert normalise(Subproblem(instance, 0, np.array([0]))).demand.tolist() == [0.0, 0.0, 0.0]


def test_the_eight_symmetries_preserve_distances_and_are_distinct():
    """Every symmetry of the unit square keeps all pairwise distances, and the 8 images of a point differ."""
    xy = torch.rand(5, 7, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    reference = torch.cdist(xy, xy)
    for index in range(NUM_SYMMETRIES):
        image = symmetry(xy, index)
        assert torch.allclose(torch.cdist(image, image), reference, atol=1e-12)
        assert bool(((image >= 0) & (image <= 1)).all())
    point = torch.tensor([0.1, 0.3], dtype=torch.float64)
    assert len({tuple(symmetry(point, i).tolist()) for i in range(NUM_SYMMETRIES)}) == NUM_SYMMETRIES


def test_augment_lays_out_copies_per_subproblem():
    """Row b * 8 + a of an augmented batch is sub-problem b under symmetry a; other fields are copied."""
    rng = np.random.default_rng(1)
    instance = _random_instance(rng, 9, 2)
    batch = build_batch([normalise(Subproblem(instance, k, np.arange(3 + 3 * k))) for k in range(2)])
    views = augment(batch, NUM_SYMMETRIES)
    assert views.size == 2 * NUM_SYMMETRIES
    for b in range(2):
        for a in range(NUM_SYMMETRIES):
            assert torch.equal(views.xy[b * NUM_SYMMETRIES + a], symmetry(batch.xy[b], a))
            assert torch.equal(views.prize[b * NUM_SYMMETRIES + a], batch.prize[b])
            assert bool(views.range[b * NUM_SYMMETRIES + a] == batch.range[b])
