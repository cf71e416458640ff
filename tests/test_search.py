"""models.search: the moves of the local search, written once."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from models.metric import EuclideanMetric
from models.search import detour, insertion_deltas, removal_deltas, reversal_deltas


@pytest.mark.parametrize("seed", range(5))
def test_reversal_deltas_are_the_change_of_length_of_each_reversed_stretch(seed):
    """Each entry [a, b] (a < b) is the length of the route with stops a..b reversed less its length;
    a >= b is inf (no move)."""
    rng = np.random.default_rng(seed)
    m = 7
    points = rng.random((m + 2, 2))  # start base, m stops, end base
    pair = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))

    def length(order):
        nodes = [0, *order, m + 1]
        return sum(pair[u, v] for u, v in itertools.pairwise(nodes))

    stops = list(range(1, m + 1))
    delta = reversal_deltas(pair)
    for a in range(m):
        for b in range(m):
            if a >= b:
                assert delta[a, b] == np.inf
            else:
                flipped = stops[:a] + stops[a : b + 1][::-1] + stops[b + 1 :]
                assert delta[a, b] == pytest.approx(length(flipped) - length(stops))


def test_one_two_opt_in_the_tree():
    """The 2-opt delta is written once: the polishing and the ALNS router both ask models.search."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "models"
    home = root / "search" / "two_opt.py"
    users = {
        p.relative_to(root).as_posix() for p in root.rglob("*.py") if p != home and "reversal_deltas(" in p.read_text()
    }
    assert users == {"search/moves.py", "planners/alns_router.py", "search/relocate.py"}


def _route_length(pair, nodes):
    """Start base -> stops -> end base, leg by leg; 0 for a route with no stops (it flies nothing)."""
    return sum(pair[u, v] for u, v in itertools.pairwise(nodes)) if len(nodes) > 2 else 0.0


@pytest.mark.parametrize("stops", [0, 1, 5])
def test_insertion_deltas_are_the_change_of_length_of_each_insertion(stops):
    """Entry [p, u] is the length of the route with target u taking index p among its stops less the
    route's length; on a route with no stops that is u's whole trip start -> u -> end."""
    rng = np.random.default_rng(stops)
    points = rng.random((12, 2))  # nodes 0..9 targets, 10 the start base, 11 the end base
    pair = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
    route, targets = list(range(stops)), np.arange(stops, 10)
    nodes = np.array([10, *route, 11])
    for distances in (pair, EuclideanMetric(points)):  # a dense matrix or the metric: the same deltas
        delta = insertion_deltas(distances, nodes, targets, flown=bool(route))
        assert delta.shape == (stops + 1, targets.size)
        for p in range(stops + 1):
            for c, u in enumerate(targets):
                longer = [10, *route[:p], int(u), *route[p:], 11]
                assert delta[p, c] == pytest.approx(_route_length(pair, longer) - _route_length(pair, nodes))


def test_padded_routes_take_their_own_flown_rule():
    """Routes of one padded array: the empty one (start -> end, padded with its end base) prices
    u's trip whole, the other one subtracts the leg u splits."""
    points = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 4.0], [0.0, 0.0], [6.0, 0.0]])  # targets 0, 1; starts 2, 3; end 4
    metric = EuclideanMetric(points)
    nodes = np.array([[2, 0, 4], [3, 4, 4]])  # UAV 0: start 2 -> target 0 -> end 4; UAV 1: 3 -> 4, empty
    delta = insertion_deltas(metric, nodes, np.array([1]), flown=np.array([True, False]))  # [2, 2, 1]
    # UAV 0, leg 2 -> 0: c(2, 1) + c(1, 0) - c(2, 0) = 3 + 5 - 4 = 4; UAV 1, leg 3 -> 4: 5 + 5 (no leg)
    assert delta[0, 0, 0] == pytest.approx(4.0)
    assert delta[1, 0, 0] == pytest.approx(10.0)


def test_removal_deltas_are_the_length_saved_by_taking_each_stop_off():
    """Entry [j] is the route's length less that of the route without stop j (its neighbours joined)."""
    rng = np.random.default_rng(3)
    points = rng.random((8, 2))  # stops 0..5, start base 6, end base 7
    pair = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
    nodes = np.array([6, 0, 1, 2, 3, 4, 5, 7])
    saved = removal_deltas(pair, nodes)
    for j in range(6):
        shorter = np.delete(nodes, j + 1)
        assert saved[j] == pytest.approx(_route_length(pair, nodes) - _route_length(pair, shorter))


def test_detour_takes_torch_tensors_as_numpy_arrays():
    """The one formula, c(a, i) + c(i, b) - c(a, b), on tensors gives the numbers it gives on arrays."""
    torch = pytest.importorskip("torch")
    into, out_of, leg = np.array([3.0, 1.0]), np.array([5.0, 2.0]), np.array([4.0, 2.5])
    flown = np.array([True, False])
    expected = detour(into, out_of, leg, flown)  # [3 + 5 - 4, 1 + 2 - 0]
    assert expected.tolist() == [4.0, 3.0]
    got = detour(*(torch.from_numpy(x) for x in (into, out_of, leg, flown)))
    assert got.tolist() == expected.tolist()


def test_one_untimed_insertion_evaluator_in_the_tree():
    """The untimed insertion delta is written once: every search asks models.search for it."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "models"
    asks = ("insertion_deltas(", "removal_deltas(", "detour(")
    home = root / "search" / "insertion.py"
    users = {
        p.relative_to(root).as_posix()
        for p in root.rglob("*.py")
        if p != home and any(a in p.read_text() for a in asks)
    }
    assert users == {
        "planners/insertion.py",
        "planners/alns_router.py",
        "search/moves.py",
        "planners/exchange.py",
        "neural/alloc_env.py",
        "search/relocate.py",
    }
