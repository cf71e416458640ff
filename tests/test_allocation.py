"""Classical allocators: every target gets a UAV or the virtual agent, K-Means with the fleet in mind."""

from __future__ import annotations

import numpy as np

from models.generate import GeneratorConfig, generate_set
from models.planners.allocation import KMeansAllocator, RandomAllocator
from models.problem import Instance


def two_neighbourhoods() -> Instance:
    """Ten heavy targets near (0.9, 0.9) (demand 0.3 each, 3.0 in all) and two light ones near (0.1, 0.1).

    UAV 0 carries 0.5 with range 3; UAV 1 carries 4.0 with range 3. Both reach both groups, so only
    capacity tells them apart: the heavy group must go to UAV 1.
    """
    heavy = np.array([[0.9, 0.9]]) + 0.01 * np.arange(10)[:, None]
    light = np.array([[0.1, 0.1], [0.12, 0.1]])
    return Instance(
        depot=[0.5, 0.5],
        xy=np.vstack([heavy, light]),
        prize=np.ones(12),
        demand=[0.3] * 10 + [0.1, 0.1],
        capacity=[0.5, 4.0],
        range=[3.0, 3.0],
    )


def test_kmeans_matches_the_heavy_cluster_to_the_big_uav():
    """Clusters go to the UAV whose capacity and range can serve them, not in arbitrary order."""
    labels = KMeansAllocator().allocate(two_neighbourhoods(), np.random.default_rng(0))
    np.testing.assert_array_equal(labels, [1] * 10 + [0, 0])


def test_kmeans_rejects_targets_no_uav_can_reach():
    """A target beyond every UAV's out-and-back range, or heavier than every UAV, goes to the virtual agent."""
    # Depot (0, 0), range 1: T0 (0.1, 0) and T1 (0.2, 0) are 0.2 and 0.4 out and back; T2 (2, 0) is 4.
    # T3 (0.3, 0) is near but weighs 5 > both capacities.
    inst = Instance(
        depot=[0, 0], xy=[[0.1, 0], [0.2, 0], [2, 0], [0.3, 0]], prize=np.ones(4), demand=[0.1, 0.1, 0.1, 5],
        capacity=[1, 1], range=[1, 1],
    )  # fmt: skip
    labels = KMeansAllocator().allocate(inst, np.random.default_rng(0))
    assert labels[2] == -1 and labels[3] == -1 and (labels[:2] >= 0).all()


def test_kmeans_serves_a_tight_corridor():
    """When no cluster looks servable as a whole, clusters still go to UAVs, and some targets are served."""
    from models.io import read_chao
    from tests.conftest import CHAO_DIR

    if not CHAO_DIR.is_dir():
        return
    inst = read_chao(CHAO_DIR / "instances" / "p2.2.a.txt")  # tmax 7.5: a narrow ellipse of reachable points
    labels = KMeansAllocator().allocate(inst, np.random.default_rng(0))
    assert (labels >= 0).any()


def test_labels_are_uavs_or_virtual_agent_and_seeded():
    """Labels lie in -1..K-1; the same generator seed gives the same allocation."""
    inst = generate_set(GeneratorConfig(num_targets=120, num_uavs=6), 1)[0]
    for allocator in (RandomAllocator(), KMeansAllocator()):
        a = allocator.allocate(inst, np.random.default_rng(3))
        b = allocator.allocate(inst, np.random.default_rng(3))
        assert a.shape == (120,) and a.min() >= -1 and a.max() <= 5
        np.testing.assert_array_equal(a, b)
    assert len(set(KMeansAllocator().allocate(inst, np.random.default_rng(3)))) == 6


def test_more_uavs_than_targets():
    """With K > N every target still gets exactly one UAV."""
    inst = generate_set(GeneratorConfig(num_targets=3, num_uavs=6), 1)[0]
    labels = KMeansAllocator().allocate(inst, np.random.default_rng(0))
    assert labels.shape == (3,) and (labels >= 0).all() and len(set(labels)) == 3


def test_single_uav_gets_every_reachable_target():
    """With K = 1, K-Means hands the one UAV every target it can reach (so kmeans+router = router on all)."""
    inst = generate_set(GeneratorConfig(num_targets=40, num_uavs=1), 1)[0]
    labels = KMeansAllocator().allocate(inst, np.random.default_rng(0))
    np.testing.assert_array_equal(labels, np.zeros(40, dtype=int))


def test_coincident_targets_make_one_cluster():
    """Three targets at one point and two UAVs: k-means makes one cluster (not an empty second one,
    whose centroid would be NaN) and every target goes to one UAV."""
    inst = Instance(
        depot=np.array([0.5, 0.5]),
        xy=np.full((3, 2), 0.6),
        prize=np.ones(3),
        demand=np.full(3, 0.1),
        capacity=np.ones(2),
        range=np.full(2, 2.0),
    )
    labels = KMeansAllocator().allocate(inst, np.random.default_rng(0))
    assert len(set(labels.tolist())) == 1 and labels[0] in (0, 1)
