"""The road-aligned frame: ``s`` along the mainline reference line, ``d`` lateral (left +),
and a lane index that is the same number along the whole road (DESIGN.md §4 "Frames").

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
        """Arc length ``s``, signed offset ``d`` (left +) and tangent angle at each point.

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
        theta = np.arctan2(self.tangent[best_seg, 1], self.tangent[best_seg, 0])
        return best_s, best_d, theta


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
        self._index_lanes()
        self._build_locator()

    def chain_length(self, chain: list[int]) -> float:
        return sum(Polyline(self.bounds[i][0]).length for i in chain)

    def _index_lanes(self) -> None:
        lane: dict[int, int] = {}
        kind: dict[int, str] = {}

        def spread_right(start: int, idx: int, k: str) -> bool:
            changed = False
            cur, i = start, idx
            while cur is not None and cur not in lane:
                lane[cur], kind[cur] = i, k
                changed = True
                cur, i = self.right_of.get(cur), i + 1
            return changed

        for lid in self.reference_lanelets:
            spread_right(lid, 0, MAINLINE)
        changed = True
        while changed:  # lanes that merge in take the index of the lane they lead into
            changed = False
            for lid in self.bounds:
                if lid in lane:
                    continue
                known = [j for j in self.successors[lid] + self.predecessors[lid] if j in lane]
                if not known:
                    # no relation in the routing graph, but a boundary that runs along part of
                    # an indexed lane's (a taper beside a longer lanelet): the lane next to it
                    beside = self._geometric_neighbour(lid, lane)
                    if beside is not None:
                        j, side = beside
                        lane[lid], kind[lid] = lane[j] + side, kind[j]
                        changed = True
                        if lid in self.right_of:
                            changed |= spread_right(self.right_of[lid], lane[lid] + 1, kind[lid])
                    continue
                if known:
                    j = known[0]
                    k = kind[j] if kind[j] == RAMP or j in self.predecessors[lid] else RAMP
                    lane[lid], kind[lid] = lane[j], k
                    changed = True
                    if lid in self.right_of:
                        changed |= spread_right(self.right_of[lid], lane[lid] + 1, kind[lid])
                    # left neighbours of a merged-in lanelet sit one lane further left
                    left = self.left_of.get(lid)
                    while left is not None and left not in lane:
                        lane[left], kind[left] = lane[self.right_of[left]] - 1, kind[lid]
                        left = self.left_of.get(left)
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
        self, lid: int, lane: dict[int, int], tol_m: float = 0.3, min_share: float = 0.3
    ) -> tuple[int, int] | None:
        """An indexed lanelet whose right (left) boundary runs, in the same direction, within
        ``tol_m`` along at least ``min_share`` of this lanelet's left (right) boundary: the
        lanelet left (right) of it, as ``(id, +1)`` (``(id, -1)``). lanelet2 relates only
        lanelets that share a whole boundary; a taper shares a part of one."""
        own = {side: resample_polyline(self.bounds[lid][b], 20) for side, b in ((+1, 0), (-1, 1))}
        for j in sorted(lane):
            for side, own_pts in own.items():
                other = self._boundary_line(j, 1 if side == +1 else 0)
                s, d, theta = other.project(own_pts)
                heading = np.diff(own_pts, axis=0)
                along = np.cos(theta[:-1]) * heading[:, 0] + np.sin(theta[:-1]) * heading[:, 1] > 0
                close = (s[:-1] >= 0) & (s[:-1] <= other.length) & (np.abs(d[:-1]) < tol_m) & along
                if close.mean() >= min_share:
                    return j, side
        return None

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
        ``max_distance_m``, else -1 (off the map)."""
        import shapely

        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        pts = shapely.points(xy)
        found = np.full(len(xy), -1, dtype=np.int64)
        pi, ti = self._tree.query(pts, predicate="within")
        # first containing lanelet per point (touching borders can give two)
        order = np.argsort(pi, kind="stable")
        pi, ti = pi[order], ti[order]
        first = np.concatenate([[True], pi[1:] != pi[:-1]]) if len(pi) else np.zeros(0, bool)
        found[pi[first]] = self._ids[ti[first]]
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
    carriageway driving along the reference, and against it (moving > 0.5 m/s)."""

    rows: int
    offroad: float
    along: float
    against: float


def road_fit(road: RoadModel, xy: np.ndarray, vxy: np.ndarray) -> RoadFit:
    lanelet = road.locate(xy)
    on = lanelet >= 0
    lane = np.full(len(xy), -1)
    lane[on] = np.vectorize(road.lane_of.get, otypes=[np.int64])(lanelet[on])
    _, _, theta = road.reference.project(xy)
    v_s = np.cos(theta) * vxy[:, 0] + np.sin(theta) * vxy[:, 1]
    indexed = lane >= 0
    n = max(len(xy), 1)
    return RoadFit(
        len(xy),
        float((~on).sum() / n),
        float((indexed & (v_s > 0.5)).sum() / n),
        float((indexed & (v_s < -0.5)).sum() / n),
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
    fits = []
    for chain in chains:
        road = RoadModel(lanelet_map, chain, max_distance_m=max_distance_m)
        fits.append((road_fit(road, xy, vxy), road.chain_length(chain), road))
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
    if len(chains) > 1:
        log.info(
            "reference carriageway: lanelets %s (%.0f%% of rows drive along it; %d candidates)",
            road.reference_lanelets,
            100 * fit.along,
            len(chains),
        )
    return road, fit
