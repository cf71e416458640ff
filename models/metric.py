"""Travel distances between the nodes of an instance: the one place every length comes from.

Plain numpy; no planner and no neural code is imported.

A :class:`Metric` answers for node indices (the numbering of :class:`models.problem.Instance`:
targets 0..N-1, start bases N..N+K-1, end bases N+K..N+2K-1), never for coordinates, so the
planners do not know whether a length is a straight line or a detour around no-fly zones:

* :meth:`Metric.pairs` gives the lengths of many legs at once (``a[i] -> b[i]``, broadcast), e.g.
  every leg of a route, or every UAV's out-and-back to every target;
* :meth:`Metric.matrix` gives the square matrix over a subset of the nodes, e.g. the targets of
  one sub-problem, so a large mission never needs the dense (N + 2K)^2 matrix;
* :meth:`Metric.subset` gives the metric of a sub-instance over some of the nodes.

Two metrics exist: :class:`EuclideanMetric` (straight lines from the coordinates, the default)
and :class:`MatrixMetric` (a given matrix, e.g. the obstacle-avoiding distances of
:meth:`models.airspace.Airspace.metric`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["EuclideanMetric", "MatrixMetric", "Metric"]


@runtime_checkable
class Metric(Protocol):
    """Distances between nodes 0..size-1, finite and >= 0, in the instance's length units."""

    @property
    def size(self) -> int:
        """The number of nodes."""

    def pairs(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Length from node ``a[i]`` to node ``b[i]``; integer arrays broadcast together -> float array."""

    def matrix(self, nodes: ArrayLike) -> np.ndarray:
        """The (m, m) matrix ``d(nodes[i], nodes[j])`` over m node indices."""

    def subset(self, nodes: ArrayLike) -> Metric:
        """The metric over ``nodes`` only: its node i is node ``nodes[i]`` of this one."""


class _SquareFromPairs:
    """:meth:`Metric.matrix` from :meth:`Metric.pairs`: one broadcast call over rows x columns."""

    def pairs(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        raise NotImplementedError

    def matrix(self, nodes: ArrayLike) -> np.ndarray:
        """The lengths between every two of ``nodes``, (m, m): ``pairs(nodes[:, None], nodes[None, :])``."""
        nodes = np.asarray(nodes, dtype=int).reshape(-1)
        return self.pairs(nodes[:, None], nodes[None, :])


@dataclass(frozen=True, eq=False)
class EuclideanMetric(_SquareFromPairs):
    """Straight lines between points: ``d(i, j) = sqrt((x_i - x_j)^2 + (y_i - y_j)^2)``.

    Every length is computed from the coordinates when asked, the same float operations for
    a leg whichever method asks (so :meth:`pairs` and :meth:`matrix` agree bit for bit).

    Parameters
    ----------
    points
        Node coordinates, shape (size, 2).
    """

    points: np.ndarray

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValueError("points must have shape (size, 2).")
        object.__setattr__(self, "points", _read_only(points))

    @property
    def size(self) -> int:
        """The number of nodes."""
        return len(self.points)

    def pairs(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Straight-line length from node ``a[i]`` to node ``b[i]`` (broadcast)."""
        diff = self.points[np.asarray(a, dtype=int)] - self.points[np.asarray(b, dtype=int)]  # [..., 2]
        return np.sqrt((diff**2).sum(-1))

    def subset(self, nodes: ArrayLike) -> EuclideanMetric:
        """Straight lines between the points of ``nodes``."""
        return EuclideanMetric(self.points[np.asarray(nodes, dtype=int).reshape(-1)])


@dataclass(frozen=True, eq=False)
class MatrixMetric(_SquareFromPairs):
    """Distances read from a given square matrix (e.g. shortest paths around no-fly zones).

    Parameters
    ----------
    array
        The matrix, shape (size, size), finite and >= 0; kept read-only. It need not be
        symmetric, and ``array[i, j]`` is the length flown from node i to node j.
    """

    array: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "array", _distance_matrix(self.array))

    @property
    def size(self) -> int:
        """The number of nodes."""
        return len(self.array)

    def pairs(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        """``array[a[i], b[i]]`` (broadcast)."""
        return self.array[np.asarray(a, dtype=int), np.asarray(b, dtype=int)]

    def subset(self, nodes: ArrayLike) -> MatrixMetric:
        """The matrix over ``nodes`` only."""
        return MatrixMetric(self.matrix(nodes))


def _distance_matrix(value: ArrayLike) -> np.ndarray:
    """``value`` as a read-only float matrix, checked square, finite and >= 0."""
    array = np.asarray(value, dtype=float)
    if array.ndim != 2 or array.shape[0] != array.shape[1]:
        raise ValueError("a distance matrix must be square.")
    if not (np.isfinite(array).all() and (array >= 0).all()):
        raise ValueError("a distance matrix must be finite and >= 0.")
    return _read_only(array)


def _read_only(array: np.ndarray) -> np.ndarray:
    """``array`` itself if it is read-only already, else a read-only copy."""
    if not array.flags.writeable:
        return array
    array = array.copy()
    array.setflags(write=False)
    return array
