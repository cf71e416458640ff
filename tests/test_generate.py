"""The instance generator reproduces the paper's Section 5.1 distribution and test protocol."""

from __future__ import annotations

import numpy as np
import pytest

from models.generate import GeneratorConfig, generate_set


def test_paper_distribution_ranges():
    """q in [0.05, 0.15], p in [0.5, 1.5], Q in [1.2, 2.4], L in [1.5, 2.5], points in the unit square."""
    for inst in generate_set(GeneratorConfig(num_targets=300, num_uavs=9), count=3):
        assert inst.num_targets == 300 and inst.num_uavs == 9
        assert inst.demand.min() >= 0.05 and inst.demand.max() <= 0.15
        assert inst.prize.min() >= 0.5 and inst.prize.max() <= 1.5
        assert inst.capacity.min() >= 1.2 and inst.capacity.max() <= 2.4
        assert inst.range.min() >= 1.5 and inst.range.max() <= 2.5
        assert (inst.xy >= 0).all() and (inst.xy <= 1).all()
        assert (inst.alpha, inst.beta) == (0.01, 0.1)


def test_same_seed_same_instances_and_independent_of_count():
    """Instance i of a set depends on (seed, N, K, i) only, not on how many are drawn."""
    config = GeneratorConfig(num_targets=80, num_uavs=6)
    a = generate_set(config, count=5, seed=2026)
    b = generate_set(config, count=2, seed=2026)
    np.testing.assert_array_equal(a[1].xy, b[1].xy)
    np.testing.assert_array_equal(a[1].capacity, b[1].capacity)
    assert not np.array_equal(a[0].xy, a[1].xy)
    assert not np.array_equal(generate_set(config, 1, seed=1)[0].xy, a[0].xy)


def test_clustered_variant_is_more_concentrated():
    """Clustered targets sit closer to their nearest neighbours than uniform ones."""

    def mean_nn(xy):
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        return d.min(1).mean()

    uniform = generate_set(GeneratorConfig(num_targets=200), 1)[0]
    clustered = generate_set(GeneratorConfig(num_targets=200, distribution="clustered"), 1)[0]
    assert mean_nn(clustered.xy) < 0.8 * mean_nn(uniform.xy)


@pytest.mark.parametrize(
    ("changes", "message"),
    [({"num_uavs": 0}, "num_uavs must be >= 1."), ({"distribution": "city"}, "distribution must be one of")],
)
def test_invalid_config_rejected(changes, message):
    """Bad generator parameters raise ValueError."""
    with pytest.raises(ValueError, match=message):
        GeneratorConfig(**changes)
