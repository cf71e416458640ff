"""No-fly zones in a planning frame, and the shortest paths that fly around them.

Plain numpy + shapely + scipy; no planner and no neural code is imported.

The zones (shapely Polygons / MultiPolygons in the planar frame of the mission, e.g. the one of
:func:`app.geo.make_frame`) are buffered by ``margin`` (mitre joins: the buffer contains every
point within ``margin`` of a zone) and merged into disjoint obstacles. A shortest path around
polygonal obstacles is a polyline whose inner vertices are convex corners of the obstacles
(Lozano-Pérez & Wesley 1979), so the distances are shortest paths in the *visibility graph*:

1. nodes: the convex corners of the obstacles (exterior rings and the rings of holes), V of them;
2. a segment is *free* when it meets no obstacle's interior: it must not intersect the obstacles
   shrunk by :data:`EPS` (one vectorised prepared-polygon ``intersects`` per obstacle);
3. corner-to-corner shortest paths ``D`` (V x V) by Dijkstra (``scipy.sparse.csgraph``);
4. for query points p, q: ``d(p, q) = |pq|`` when pq is free, else
   ``min_{u, v} |pu| + D[u, v] + |vq|`` over the corners u seen from p and v seen from q,
   computed as two min-plus products in numpy.

A point inside a (buffered) obstacle sees nothing: its distances are ``inf``, as are those
between points that no path joins (e.g. a target ringed by zones). :meth:`Airspace.metric` gives
the distances over an instance's nodes as a :class:`models.metric.MatrixMetric` (``inf`` closed
to a ceiling above every range), the metric the planners read through ``Instance.metric``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from .metric import MatrixMetric

__all__ = ["EPS", "Airspace", "close_unreachable"]

#: Obstacles are shrunk by this much (planning units, relative to an extent of 1) for the
#: "meets the interior" test, so that paths may run along an obstacle's boundary.
EPS = 1e-9
#: Rows of query points per chunk in the min-plus products (bounds memory to ~chunk * P * V floats).
_CHUNK = 8


@dataclass(frozen=True, eq=False)
class Airspace:
    """No-fly zones in one planar frame, buffered by ``margin``, with their visibility graph.

    Parameters
    ----------
    zones
        One shapely Polygon or MultiPolygon per zone, in planning units.
    margin
        Clearance kept from every zone, in planning units (>= 0).
    """

    zones: Sequence[BaseGeometry]
    margin: float = 0.0

    def __post_init__(self) -> None:
        zones = tuple(self.zones)
        for z, zone in enumerate(zones):
            if not isinstance(zone, Polygon | MultiPolygon) or zone.is_empty:
                raise ValueError(f"zone {z} must be a non-empty Polygon or MultiPolygon.")
            if not zone.is_valid:
                raise ValueError(f"zone {z} is not a valid polygon ({shapely.is_valid_reason(zone)}).")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError("margin must be finite and >= 0.")
        object.__setattr__(self, "zones", zones)
        object.__setattr__(self, "margin", float(self.margin))

    # -- the zones -------------------------------------------------------------
    @cached_property
    def buffered(self) -> tuple[BaseGeometry, ...]:
        """Each zone grown by ``margin`` (mitre joins), in input order."""
        if self.margin == 0:
            return tuple(self.zones)  # already a tuple (__post_init__): the same object
        return tuple(z.buffer(self.margin, join_style="mitre", mitre_limit=2.0) for z in self.zones)

    @cached_property
    def _obstacles(self) -> tuple[Polygon, ...]:
        """The buffered zones merged into disjoint polygons, rings oriented (exterior CCW)."""
        merged = shapely.union_all(list(self.buffered)) if self.zones else Polygon()
        return tuple(orient(p, 1.0) for p in getattr(merged, "geoms", [merged]) if not p.is_empty)

    @cached_property
    def _shrunk(self) -> tuple[Polygon, ...]:
        """The obstacles shrunk by :data:`EPS`, prepared for fast vectorised ``intersects``."""
        eps = EPS * max(1.0, self._extent)
        shrunk = tuple(s for s in (p.buffer(-eps, join_style="mitre") for p in self._obstacles) if not s.is_empty)
        for s in shrunk:
            shapely.prepare(s)
        return shrunk

    @cached_property
    def _extent(self) -> float:
        if not self._obstacles:
            return 1.0
        x0, y0, x1, y1 = MultiPolygon(list(self._obstacles)).bounds
        return float(max(x1 - x0, y1 - y0, 1e-12))

    def zone_of(self, points: np.ndarray, *, buffered: bool = True) -> np.ndarray:
        """Index of the first zone each point lies in, or -1; (P, 2) -> (P,) int.

        With ``buffered`` (the default) a point within ``margin`` of a zone counts as inside
        (no path reaches it); a point on the boundary of the buffered zone does not.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        found = np.full(len(points), -1)
        zones = self.buffered if buffered else self.zones
        eps = EPS * max(1.0, self._extent) if buffered else 0.0
        for z in reversed(range(len(zones))):
            inside = shapely.contains_xy(zones[z].buffer(-eps) if eps else zones[z], points[:, 0], points[:, 1])
            found[inside] = z
        return found

    # -- visibility --------------------------------------------------------------
    @cached_property
    def corners(self) -> np.ndarray:
        """The convex corners of the obstacles, (V, 2): the only inner vertices of shortest paths."""
        out = [np.zeros((0, 2))]
        for poly in self._obstacles:
            for ring in (poly.exterior, *poly.interiors):  # oriented: the obstacle lies on the left
                xy = np.asarray(ring.coords)[:-1]
                before, after = xy - np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0) - xy
                turn = before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0]
                out.append(xy[turn > 0])
        return np.concatenate(out)

    def free(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment a[i] -> b[i] meets no obstacle's interior; (S, 2), (S, 2) -> (S,) bool."""
        a, b = np.asarray(a, dtype=float).reshape(-1, 2), np.asarray(b, dtype=float).reshape(-1, 2)
        ok = np.ones(len(a), dtype=bool)
        if len(a) == 0 or len(self._shrunk) == 0:
            return ok
        lo, hi = np.minimum(a, b), np.maximum(a, b)  # [S, 2] segment bounding boxes
        boxes = np.array([o.bounds for o in self._shrunk])  # [O, 4] obstacle bounding boxes
        near = (lo[:, None, 0] <= boxes[:, 2]) & (hi[:, None, 0] >= boxes[:, 0])
        near &= (lo[:, None, 1] <= boxes[:, 3]) & (hi[:, None, 1] >= boxes[:, 1])  # [S, O]
        # Only segments whose box meets an obstacle's become shapely lines; each meets GEOS
        # (a prepared polygon) once per such obstacle, until one blocks it.
        cand = np.flatnonzero(near.any(1))
        lines = shapely.linestrings(np.stack([a[cand], b[cand]], axis=1))  # [C] segments
        for o, obstacle in enumerate(self._shrunk):
            sub = np.flatnonzero(near[cand, o] & ok[cand])
            ok[cand[sub[shapely.intersects(obstacle, lines[sub])]]] = False
        return ok

    def _sight(self, points: np.ndarray) -> np.ndarray:
        """Lengths from each point to each corner it sees, inf where blocked; (P, 2) -> (P, V)."""
        c = self.corners
        p_idx, c_idx = np.divmod(np.arange(len(points) * len(c)), len(c))
        ok = self.free(points[p_idx], c[c_idx])
        length = np.hypot(*(points[p_idx] - c[c_idx]).T)
        return np.where(ok, length, np.inf).reshape(len(points), len(c))

    @cached_property
    def _corner_paths(self) -> tuple[np.ndarray, np.ndarray]:
        """Shortest corner-to-corner lengths D (V x V) and Dijkstra predecessors."""
        c, v = self.corners, len(self.corners)
        i, j = np.triu_indices(v, 1)
        ok = self.free(c[i], c[j])
        w = np.hypot(*(c[i[ok]] - c[j[ok]]).T)
        graph = coo_matrix((w, (i[ok], j[ok])), shape=(v, v)).tocsr()
        dist, pred = shortest_path(graph, method="D", directed=False, return_predecessors=True)
        return dist, pred

    # -- distances and paths ---------------------------------------------------
    def distance_matrix(self, points: np.ndarray) -> np.ndarray:
        """Obstacle-avoiding shortest-path lengths between all points, (P, 2) -> (P, P), planning units.

        Symmetric with a zero diagonal; ``inf`` for a pair no path joins (a point in a zone).
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        p = len(points)
        direct = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))  # [P, P]
        if not self._obstacles or p == 0:
            return direct
        # 1. Which pairs fly straight: test each unordered pair once.
        i, j = np.triu_indices(p, 1)
        free = np.zeros((p, p), dtype=bool)
        free[i, j] = self.free(points[i], points[j])
        free |= free.T
        np.fill_diagonal(free, True)
        # 2. The others go corner to corner: via[p, q] = min_v (min_u A[p, u] + D[u, v]) + A[q, v].
        sight, (corner_dist, _) = self._sight(points), self._corner_paths  # [P, V], [V, V]
        to_corner = _min_plus(sight, corner_dist)  # [P, V] shortest p -> corner v
        via = _min_plus(to_corner, sight.T)  # [P, P]
        out = np.where(free, direct, np.minimum(via, via.T))
        return out

    def metric(self, points: np.ndarray, ceiling: float) -> MatrixMetric:
        """The obstacle-avoiding distances between ``points`` as a metric (e.g. over an instance's
        :attr:`~models.problem.Instance.points`, for ``Instance(..., metric=...)``).

        Pairs no path joins get ``ceiling`` (:func:`close_unreachable`; choose it above every
        UAV's range, e.g. ``2 * max range + 1``, so no feasible route flies them).
        """
        return MatrixMetric(close_unreachable(self.distance_matrix(points), ceiling))

    def path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The shortest polyline from point a to point b around the obstacles, (M, 2) planning units.

        ``[a, b]`` when the segment is free; raises ValueError when no path joins them.
        """
        a, b = np.asarray(a, dtype=float).reshape(2), np.asarray(b, dtype=float).reshape(2)
        if not self._obstacles or self.free(a, b)[0]:
            return np.array([a, b])
        sight = self._sight(np.array([a, b]))  # [2, V]
        corner_dist, pred = self._corner_paths
        total = sight[0][:, None] + corner_dist + sight[1][None, :]  # [V (u), V (v)]
        u, v = np.unravel_index(np.argmin(total), total.shape)
        if not np.isfinite(total[u, v]):
            raise ValueError("no path joins these points (one lies in a zone or is ringed by zones).")
        chain = [v]
        while chain[-1] != u:
            chain.append(pred[u, chain[-1]])
        return np.vstack([a, self.corners[chain[::-1]], b])

    def route_path(self, stops: np.ndarray) -> np.ndarray:
        """The polyline flown through ``stops`` in order (e.g. start base, targets, end base), (M, 2)."""
        stops = np.asarray(stops, dtype=float).reshape(-1, 2)
        if len(stops) < 2:
            return stops
        legs = [self.path(stops[s], stops[s + 1]) for s in range(len(stops) - 1)]
        return np.vstack([legs[0], *(leg[1:] for leg in legs[1:])])


def _min_plus(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Min-plus product ``out[i, j] = min_k left[i, k] + right[k, j]``; (A, B), (B, C) -> (A, C)."""
    out = np.full((left.shape[0], right.shape[1]), np.inf)
    if left.shape[1] == 0:
        return out
    for r in range(0, left.shape[0], _CHUNK):
        out[r : r + _CHUNK] = (left[r : r + _CHUNK, :, None] + right[None, :, :]).min(1)
    return out


def close_unreachable(dist: np.ndarray, ceiling: float) -> np.ndarray:
    """``dist`` with every ``inf`` replaced by ``ceiling`` (e.g. above every UAV's range), so that
    :class:`models.problem.Instance` accepts it and no feasible route uses such a leg."""
    if not (np.isfinite(ceiling) and ceiling >= 0):
        raise ValueError("ceiling must be finite and >= 0.")
    return np.where(np.isfinite(dist), dist, float(ceiling))
