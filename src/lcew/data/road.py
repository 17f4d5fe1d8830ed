"""The road-aligned frame: ``s`` along the mainline reference line, ``d`` lateral (left +),
and a lane index that is the same number along the whole road (docs/decisions.md, "Frames").

The reference line is the mainline's left (median-side) border, built from the map: a
chain of lanelets that have no left neighbour — on a map with several carriageways, the one
most of the tracks drive along (:func:`road_for_tracks`), unless the config names the
lanelets. Lanes are counted from that border (0 = leftmost). Lanelets right of it get their
index through neighbours (lanelet2's routing graph); a lanelet that continues another one
(its only successor or predecessor: a seam, a taper) keeps that lane's index and kind;
lanelets that merge in (a ramp) inherit the index of the lanelet they lead into, so the inner
ramp lane is already lane 2 on the ramp if it becomes lane 2 of the merge area. Works on
curved roads: nothing assumes straight lanes.

Points farther than ``max_distance_m`` from every lanelet are off the map: lanelet -1, lane
-1, kind ``offroad`` (they take part in nothing lane-based).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pandas as pd

from lcew.data.lanelet2 import LaneletMap, resample_polyline
from lcew.errors import DataError

log = logging.getLogger(__name__)

MAINLINE, RAMP, OTHER, OFFROAD = "mainline", "ramp", "other", "offroad"
#: boundaries of lanelets side by side lie within this of each other (drawn, not surveyed, lines)
NEIGHBOUR_TOL_M = 0.3
# The scope of the road frame: one highway carriageway. On a highway hardly a row heads more
# than TURN_LIMIT_DEG off the road (a lane change is ~5 degrees); at an intersection or a
# roundabout a large share does, and its "reference line" bends round a corner or a ring.
TURN_LIMIT_DEG = 45.0
MAX_TURNED_SHARE = 0.05
MAX_REFERENCE_TURN_DEG = 90.0
#: a larger share of on-map rows outside the reference carriageway is worth a warning
DROPPED_WARN_SHARE = 0.05


@dataclass
class Polyline:
    """A polyline with arc length, for projections (the Frenet frame)."""

    points: np.ndarray

    def __post_init__(self) -> None:
        from scipy.spatial import cKDTree

        seg = np.diff(self.points, axis=0)
        self.seg_len = np.linalg.norm(seg, axis=1)
        keep = np.concatenate([[True], self.seg_len > 1e-9])
        self.points = self.points[keep]
        seg = np.diff(self.points, axis=0)
        self.seg_len = np.linalg.norm(seg, axis=1)
        self.tangent = seg / self.seg_len[:, None]
        self.s0 = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        # heading at each vertex: the bisector of the segments meeting there, unwrapped along
        # the line (at the ends: the end segment's turned on by half the next kink, as a bend
        # drawn in chords continues); between vertices it is interpolated by arc length, so
        # that the frame turns smoothly instead of jumping at every kink of a few-vertex
        # lanelet border (a 5 degree kink at 15 m/s is a 1.3 m/s jump of v_d)
        seg_angle = np.unwrap(np.arctan2(self.tangent[:, 1], self.tangent[:, 0]))
        inner = 0.5 * (seg_angle[1:] + seg_angle[:-1])
        first, last = seg_angle[:1], seg_angle[-1:]
        if len(seg_angle) > 1:
            first = first - 0.5 * (seg_angle[1] - seg_angle[0])
            last = last + 0.5 * (seg_angle[-1] - seg_angle[-2])
        self.vertex_angle = np.concatenate([first, inner, last])
        # dense samples only to find the candidate segment quickly
        step = 0.5
        n = max(2, int(self.s0[-1] / step) + 1)
        s_dense = np.linspace(0.0, self.s0[-1], n)
        self._dense_seg = np.clip(
            np.searchsorted(self.s0, s_dense, side="right") - 1, 0, len(self.seg_len) - 1
        )
        dense = np.column_stack(
            [np.interp(s_dense, self.s0, self.points[:, 0]), np.interp(s_dense, self.s0, self.points[:, 1])]
        )
        self._tree = cKDTree(dense)

    @property
    def length(self) -> float:
        return float(self.s0[-1])

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arc length ``s``, signed offset ``d`` (left +) and the frame's heading at each point.

        ``s`` and ``d`` are the exact foot point on the polyline (lanelet2's arc coordinates);
        the heading is the vertex headings interpolated along ``s`` (continuous in ``s``).
        Points beyond the ends project onto the extended end segments (s < 0 or s > length).
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        _, k = self._tree.query(xy)
        seg0 = self._dense_seg[k]
        nseg = len(self.seg_len)
        best_s = np.empty(len(xy))
        best_d = np.empty(len(xy))
        best_dist = np.full(len(xy), np.inf)
        best_seg = np.zeros(len(xy), dtype=np.int64)
        for off in (-1, 0, 1):  # the nearest dense sample lies on or next to the right segment
            seg = np.clip(seg0 + off, 0, nseg - 1)
            rel = xy - self.points[seg]
            t = np.einsum("ij,ij->i", rel, self.tangent[seg])
            lo = np.where(seg == 0, -np.inf, 0.0)
            hi = np.where(seg == nseg - 1, np.inf, self.seg_len[seg])
            tc = np.clip(t, lo, hi)
            foot = self.points[seg] + self.tangent[seg] * tc[:, None]
            dist = np.linalg.norm(xy - foot, axis=1)
            d = self.tangent[seg, 0] * rel[:, 1] - self.tangent[seg, 1] * rel[:, 0]
            better = dist < best_dist - 1e-12
            best_dist = np.where(better, dist, best_dist)
            best_s = np.where(better, self.s0[seg] + tc, best_s)
            best_d = np.where(better, np.where(d < 0, -dist, dist), best_d)
            best_seg = np.where(better, seg, best_seg)
        return best_s, best_d, self.heading_at(best_s)

    def heading_at(self, s: np.ndarray) -> np.ndarray:
        """The frame's heading at arc length ``s`` (constant beyond the ends)."""
        return np.interp(np.asarray(s, dtype=float), self.s0, self.vertex_angle)


class RoadModel:
    """Lane topology of a lanelet2 map and the mainline reference line."""

    def __init__(
        self,
        lanelet_map: LaneletMap,
        reference_lanelets: list[int] | None = None,
        connect_tol: float = 0.5,
        max_distance_m: float = 2.0,
    ):
        self.map = lanelet_map
        self.tol = connect_tol
        self.max_distance_m = float(max_distance_m)
        self.bounds = {lid: (ll.left, ll.right) for lid, ll in lanelet_map.lanelets.items()}
        self.left_of, self.right_of = lanelet_map.left_of, lanelet_map.right_of
        self.successors = {i: lanelet_map.successors.get(i, []) for i in self.bounds}
        self.predecessors = {i: lanelet_map.predecessors.get(i, []) for i in self.bounds}
        if reference_lanelets:
            self.reference_lanelets = list(reference_lanelets)
        else:
            chains = left_chains(lanelet_map)
            self.reference_lanelets = max(chains, key=lambda c: self.chain_length(c))
        unknown = [i for i in self.reference_lanelets if i not in self.bounds]
        if unknown:
            raise DataError(
                f"reference lanelet {unknown[0]} is not in the map",
                file=lanelet_map.source,
                field="data.reference_lanelets",
            )
        pts = [self.bounds[i][0] for i in self.reference_lanelets]
        ref = np.vstack(
            [pts[0]]
            + [p[1:] if np.linalg.norm(p[0] - q[-1]) < self.tol else p for q, p in zip(pts[:-1], pts[1:])]
        )
        self.reference = Polyline(ref)
        self._boundary_lines: dict[tuple[int, int], Polyline] = {}
        self._near: dict[int, list[int]] | None = None
        self._index_lanes()
        self._build_locator()

    def reference_turn_deg(self) -> float:
        """How far the reference line's heading ranges over its length, degrees."""
        angle = self.reference.vertex_angle
        return float(np.rad2deg(angle.max() - angle.min()))

    def chain_length(self, chain: list[int]) -> float:
        return chain_length(self.map, chain)

    def _index_lanes(self) -> None:
        """Lane index and kind of every lanelet reachable from the reference.

        Evidence in order of strength, each round taking the strongest that any unindexed
        lanelet has: (1) beside an indexed lanelet (lanelet2's left / right relation, or a
        boundary running along part of one: a taper) -> the next lane over; (2) continuing an
        indexed predecessor (a seam) -> its lane and kind; (3) leading into an indexed lanelet
        (a ramp merging in) -> that lane, kind ramp. A taper that ends in the lane it merges into
        thus keeps the number of the lane it continues, not the one its successor has.
        """
        lane: dict[int, int] = {}
        kind: dict[int, str] = {}

        def assign(lid: int, idx: int, k: str) -> None:
            lane[lid], kind[lid] = idx, k
            cur, i = self.right_of.get(lid), idx + 1
            while cur is not None and cur not in lane:  # its right neighbours: the next lanes
                lane[cur], kind[cur] = i, k
                cur, i = self.right_of.get(cur), i + 1
            left = self.left_of.get(lid)
            while left is not None and left not in lane:  # ... and its left ones
                lane[left], kind[left] = lane[self.right_of[left]] - 1, k
                left = self.left_of.get(left)

        for lid in self.reference_lanelets:
            if lid not in lane:
                assign(lid, 0, MAINLINE)
        tried: dict[int, tuple[int, ...]] = {}  # the indexed candidates a lanelet was tested against
        while True:
            todo = [lid for lid in self.bounds if lid not in lane]
            found = None
            for lid in todo:  # (1) beside an indexed lanelet
                near = tuple(j for j in self._near_lanelets(lid) if j in lane)
                if not near or tried.get(lid) == near:
                    continue
                tried[lid] = near
                beside = self._geometric_neighbour(lid, near)
                if beside is not None:
                    j, side = beside
                    found = (lid, lane[j] + side, kind[j])
                    break
            if found is None:  # (2) the continuation of an indexed lanelet
                for lid in todo:
                    prev = [j for j in self.predecessors[lid] if j in lane]
                    if prev:
                        found = (lid, lane[prev[0]], kind[prev[0]])
                        break
            if found is None:  # (3) merging into an indexed lanelet
                for lid in todo:
                    nxt = [j for j in self.successors[lid] if j in lane]
                    if nxt:
                        found = (lid, lane[nxt[0]], RAMP)
                        break
            if found is None:
                break
            assign(*found)
        self.lane_of = {lid: lane.get(lid, -1) for lid in self.bounds}
        self.kind_of = {lid: kind.get(lid, OTHER) for lid in self.bounds}
        # lane centre line of each lanelet in road coordinates, for d(lane centre) at any s
        self._centre_sd = {}
        for lid, (left, right) in self.bounds.items():
            n = max(len(left), len(right), 2) * 4
            centre = 0.5 * (resample_polyline(left, n) + resample_polyline(right, n))
            s, d, _ = self.reference.project(centre)
            order = np.argsort(s)
            self._centre_sd[lid] = (s[order], d[order])

    def _geometric_neighbour(
        self, lid: int, indexed: tuple[int, ...], tol_m: float = NEIGHBOUR_TOL_M, min_share: float = 0.3
    ) -> tuple[int, int] | None:
        """An indexed lanelet whose right (left) boundary runs, in the same direction, within
        ``tol_m`` along at least ``min_share`` of this lanelet's left (right) boundary: the
        lanelet left (right) of it, as ``(id, +1)`` (``(id, -1)``). lanelet2 relates only
        lanelets that share a whole boundary; a taper shares a part of one. Only lanelets whose
        boundaries come within ``tol_m`` of this one's are projected onto (an R-tree query)."""
        own = {side: resample_polyline(self.bounds[lid][b], 20) for side, b in ((+1, 0), (-1, 1))}
        for j in indexed:
            for side, own_pts in own.items():
                other = self._boundary_line(j, 1 if side == +1 else 0)
                s, d, theta = other.project(own_pts)
                heading = np.diff(own_pts, axis=0)
                along = np.cos(theta[:-1]) * heading[:, 0] + np.sin(theta[:-1]) * heading[:, 1] > 0
                close = (s[:-1] >= 0) & (s[:-1] <= other.length) & (np.abs(d[:-1]) < tol_m) & along
                if close.mean() >= min_share:
                    return j, side
        return None

    def _near_lanelets(self, lid: int) -> list[int]:
        """Other lanelets with a boundary within ``NEIGHBOUR_TOL_M`` of one of ``lid``'s, sorted
        (the candidates of the geometric neighbour test; one R-tree query for all lanelets)."""
        if self._near is None:
            import shapely

            ids = np.array(list(self.bounds), dtype=np.int64)
            lines = [shapely.LineString(b) for i in ids for b in self.bounds[int(i)]]
            owner = np.repeat(ids, 2)
            src, dst = shapely.STRtree(lines).query(lines, predicate="dwithin", distance=NEIGHBOUR_TOL_M)
            self._near = {int(i): set() for i in ids}
            for a, b in zip(owner[src].tolist(), owner[dst].tolist()):
                if a != b:
                    self._near[a].add(b)
            self._near = {i: sorted(v) for i, v in self._near.items()}
        return self._near[lid]

    def _boundary_line(self, lid: int, which: int) -> Polyline:
        """Lanelet ``lid``'s left (0) or right (1) boundary as a Polyline, built once."""
        key = (lid, which)
        if key not in self._boundary_lines:
            self._boundary_lines[key] = Polyline(self.bounds[lid][which])
        return self._boundary_lines[key]

    def _build_locator(self) -> None:
        import shapely

        self._ids = np.array(list(self.bounds))
        polys = [
            shapely.Polygon(np.vstack([left, right[::-1]])).buffer(0) for left, right in self.bounds.values()
        ]
        self._tree = shapely.STRtree(polys)

    # -- queries ---------------------------------------------------------------------------

    def merge_area(self) -> tuple[float, float] | None:
        """s-range of the mainline lanelets that a ramp lanelet leads into; None without a ramp."""
        merged = [
            lid
            for lid in self.bounds
            if self.kind_of[lid] == MAINLINE and any(self.kind_of[p] == RAMP for p in self.predecessors[lid])
        ]
        if not merged:
            return None
        s = np.concatenate([self._centre_sd[lid][0] for lid in merged])
        return float(s.min()), float(s.max())

    def locate(self, xy: np.ndarray) -> np.ndarray:
        """Lanelet id of each point: the lanelet containing it, else the nearest one within
        ``max_distance_m``, else -1 (off the map). In several at once — lanelets that overlap
        where a taper converges onto the lane it merges into, as real maps draw them — the one
        whose centre line is nearest (a car on lane 0's centre is in lane 0, not in the taper
        that reaches over it)."""
        import shapely

        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        pts = shapely.points(xy)
        found = np.full(len(xy), -1, dtype=np.int64)
        pi, ti = self._tree.query(pts, predicate="within")
        order = np.argsort(pi, kind="stable")
        pi, ti = pi[order], ti[order]
        first = np.concatenate([[True], pi[1:] != pi[:-1]]) if len(pi) else np.zeros(0, bool)
        found[pi[first]] = self._ids[ti[first]]
        several = np.flatnonzero(~first)
        if len(several):
            pts_multi = np.unique(pi[several])
            rows = np.isin(pi, pts_multi)
            p_idx, lids = pi[rows], self._ids[ti[rows]]
            s, d, _ = self.reference.project(xy[p_idx])
            off = np.abs(d - self.lane_centre_d(lids, s))
            best = np.lexsort((off, p_idx))  # per point, the smallest offset first
            p_sorted = p_idx[best]
            take = np.concatenate([[True], p_sorted[1:] != p_sorted[:-1]])
            found[p_sorted[take]] = lids[best][take]
        missing = np.flatnonzero(found < 0)
        if len(missing):
            mi, mt = self._tree.query_nearest(
                pts[missing], max_distance=self.max_distance_m, return_distance=False
            )
            found[missing[mi]] = self._ids[mt]
        return found

    def lane_centre_d(self, lanelet: np.ndarray, s: np.ndarray) -> np.ndarray:
        out = np.full(len(s), np.nan)
        for lid in np.unique(lanelet[lanelet >= 0]):
            m = lanelet == lid
            cs, cd = self._centre_sd[int(lid)]
            out[m] = np.interp(s[m], cs, cd)
        return out

    def to_road_frame(self, tracks: pd.DataFrame) -> pd.DataFrame:
        """Add s, d, heading and velocity in the road frame, lanelet, lane index and road kind."""
        xy = tracks[["x", "y"]].to_numpy(dtype=float)
        s, d, theta = self.reference.project(xy)
        lanelet = self.locate(xy)
        vx, vy = tracks["vx"].to_numpy(dtype=float), tracks["vy"].to_numpy(dtype=float)
        c, sn = np.cos(theta), np.sin(theta)
        psi_rel = np.angle(np.exp(1j * (tracks["psi_rad"].to_numpy(dtype=float) - theta)))
        lane_of, kind_of = {**self.lane_of, -1: -1}, {**self.kind_of, -1: OFFROAD}
        lane = np.vectorize(lane_of.get, otypes=[np.int64])(lanelet)
        kind = np.vectorize(kind_of.get, otypes=[object])(lanelet)
        return tracks.assign(
            s=s,
            d=d,
            psi_rel=psi_rel,
            v_s=c * vx + sn * vy,
            v_d=-sn * vx + c * vy,
            lanelet=lanelet,
            lane=lane,
            road_kind=kind,
            d_lane_centre=self.lane_centre_d(lanelet, s),
        )


def chain_length(lanelet_map: LaneletMap, chain: list[int]) -> float:
    """Length of a chain of lanelets along their left borders, m."""
    return sum(Polyline(lanelet_map.lanelets[i].left).length for i in chain)


def left_chains(lanelet_map: LaneletMap) -> list[list[int]]:
    """Chains (in driving order, along successors) of the lanelets that have no left
    neighbour: each a candidate left border of a carriageway."""
    leftmost = sorted(i for i in lanelet_map.lanelets if i not in lanelet_map.left_of)
    if not leftmost:
        raise DataError(
            "cannot find the road's left border: every lanelet has a left "
            "neighbour; name the reference lanelets in the config",
            file=lanelet_map.source,
            field="data.reference_lanelets",
        )
    is_left = set(leftmost)
    nxt = {i: [j for j in lanelet_map.successors.get(i, []) if j in is_left] for i in leftmost}
    has_prev = {j for succ in nxt.values() for j in succ}
    chains = []
    for head in (i for i in leftmost if i not in has_prev):
        chain, seen = [head], {head}
        while nxt[chain[-1]] and nxt[chain[-1]][0] not in seen:
            chain.append(nxt[chain[-1]][0])
            seen.add(chain[-1])
        chains.append(chain)
    return chains or [[i] for i in leftmost]  # a ring road: every lanelet has a predecessor


@dataclass
class RoadFit:
    """How the tracks sit on a road frame: shares of rows off the map, on the indexed
    carriageway driving along the reference, and against it (moving > 0.5 m/s); and, of the
    rows moving on the indexed lanes, the share heading more than ``TURN_LIMIT_DEG`` off the
    reference (crossing or turning traffic: not a carriageway)."""

    rows: int
    offroad: float
    along: float
    against: float
    turned: float = 0.0
    #: on the map, but on lanelets outside the reference carriageway (another road)
    unindexed: float = 0.0


def road_fit(road: RoadModel, xy: np.ndarray, vxy: np.ndarray) -> RoadFit:
    lanelet = road.locate(xy)
    on = lanelet >= 0
    lane = np.full(len(xy), -1)
    lane[on] = np.vectorize(road.lane_of.get, otypes=[np.int64])(lanelet[on])
    _, _, theta = road.reference.project(xy)
    v_s = np.cos(theta) * vxy[:, 0] + np.sin(theta) * vxy[:, 1]
    indexed = lane >= 0
    n = max(len(xy), 1)
    speed = np.hypot(vxy[:, 0], vxy[:, 1])
    moving = indexed & (speed > 1.0)
    off_axis = np.abs(np.angle(np.exp(1j * (np.arctan2(vxy[:, 1], vxy[:, 0]) - theta))))
    turned = moving & (off_axis > np.deg2rad(TURN_LIMIT_DEG)) & (off_axis < np.deg2rad(180 - TURN_LIMIT_DEG))
    return RoadFit(
        len(xy),
        float((~on).sum() / n),
        float((indexed & (v_s > 0.5)).sum() / n),
        float((indexed & (v_s < -0.5)).sum() / n),
        float(turned.sum() / max(moving.sum(), 1)),
        float((on & ~indexed).sum() / n),
    )


def road_for_tracks(
    lanelet_map: LaneletMap,
    xy: np.ndarray,
    vxy: np.ndarray,
    reference_lanelets: list[int] | None = None,
    max_distance_m: float = 2.0,
    sample_rows: int = 50_000,
) -> tuple[RoadModel, RoadFit]:
    """The road frame the tracks drive in: with ``reference_lanelets`` that one; else, of the
    candidate left borders (:func:`left_chains`), the one along which most rows drive (ties:
    the longer). Stops when most rows are off the map, or drive against the reference — a
    map of another place or frame, or the wrong carriageway named."""
    xy, vxy = np.asarray(xy, dtype=float), np.asarray(vxy, dtype=float)
    if len(xy) > sample_rows:  # evenly spaced rows: enough to tell carriageways apart
        pick = np.linspace(0, len(xy) - 1, sample_rows).astype(np.int64)
        xy, vxy = xy[pick], vxy[pick]
    chains = [list(reference_lanelets)] if reference_lanelets else left_chains(lanelet_map)
    fits, covered = [], set()
    lengths = {tuple(c): chain_length(lanelet_map, c) for c in chains}
    for chain in sorted(chains, key=lambda c: -lengths[tuple(c)]):
        # a chain inside a carriageway already indexed (a taper has no left neighbour either)
        # is no other carriageway's left border
        if set(chain) <= covered:
            continue
        road = RoadModel(lanelet_map, chain, max_distance_m=max_distance_m)
        covered |= {lid for lid, lane in road.lane_of.items() if lane >= 0}
        fits.append((road_fit(road, xy, vxy), lengths[tuple(chain)], road))
    fit, _, road = max(fits, key=lambda f: (round(f[0].along, 3), f[1]))
    where = f"map {lanelet_map.source}"
    if fit.offroad > 0.5:
        raise DataError(
            f"{fit.offroad:.0%} of the track rows lie more than {max_distance_m:g} m from every lanelet "
            f"of {where}: the map does not belong to these tracks (another location, or another "
            "coordinate frame / projection origin: data.map_origin)",
            field="data.map_file",
        )
    on_map = 1.0 - fit.offroad
    elsewhere = on_map - fit.along - fit.against
    if fit.against > fit.along or fit.along < 0.3 * on_map:
        raise DataError(
            f"only {fit.along:.0%} of the track rows drive along the reference carriageway (lanelets "
            f"{road.reference_lanelets}), {fit.against:.0%} against it, {elsewhere:.0%} "
            f"elsewhere on the map ({where}): name the left-border lanelets of the carriageway the "
            "tracks drive in (data.reference_lanelets)",
            field="data.reference_lanelets",
        )
    if fit.turned > MAX_TURNED_SHARE:
        raise DataError(
            f"{fit.turned:.0%} of the rows moving on the lanes of the reference carriageway (lanelets "
            f"{road.reference_lanelets}) head more than {TURN_LIMIT_DEG:g} degrees off its reference line: "
            f"{where} is not a highway carriageway (an intersection or a roundabout?). LCEW's road frame "
            "(s along one reference line, lanes counted from its left border) covers highway "
            "carriageways such as merges; name one with data.reference_lanelets",
            field="data.map_file",
        )
    turn = road.reference_turn_deg()
    if turn > MAX_REFERENCE_TURN_DEG:
        raise DataError(
            f"the reference line (lanelets {road.reference_lanelets}) turns by {turn:.0f} degrees: {where} "
            f"is not a highway carriageway (a roundabout or an intersection?); LCEW's road frame covers "
            f"carriageways whose reference turns by at most {MAX_REFERENCE_TURN_DEG:g} degrees",
            field="data.map_file",
        )
    if len(chains) > 1:
        log.info(
            "reference carriageway: lanelets %s (%.0f%% of rows drive along it; %d candidates)",
            road.reference_lanelets,
            100 * fit.along,
            len(chains),
        )
    dropped = fit.against + fit.unindexed
    if on_map > 0 and dropped / on_map > DROPPED_WARN_SHARE:
        log.warning(
            "%.0f%% of the rows on the map are not driving along the reference carriageway (lanelets "
            "%s): %.0f%% on lanelets outside it (another carriageway or road), %.0f%% against its "
            "direction; they take part in nothing lane-based (data.reference_lanelets picks the "
            "carriageway, data.tracks_glob the files)",
            100 * dropped / on_map,
            road.reference_lanelets,
            100 * fit.unindexed / on_map,
            100 * fit.against / on_map,
        )
    return road, fit
