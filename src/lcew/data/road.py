"""The road-aligned frame: ``s`` along the mainline reference line, ``d`` lateral (left +),
and a lane index that is the same number along the whole road (DESIGN.md §4 "Frames").

The reference line is the mainline's left (median-side) border, built from the map:
the longest chain of lanelets that have no left neighbour, unless the config names the
lanelets. Lanes are counted from that border (0 = leftmost). Lanelets right of it get
their index through neighbours (shared boundary ways); lanelets that merge in (a ramp)
inherit it from the lanelet they lead into, so the inner ramp lane is already lane 2 on
the ramp if it becomes lane 2 of the merge area. Works on curved roads: nothing assumes
straight lanes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from lcew.data.lanelet2 import Lanelet, LaneletMap, resample_polyline
from lcew.errors import DataError

MAINLINE, RAMP, OTHER = "mainline", "ramp", "other"


def _orient(ll: Lanelet) -> tuple[np.ndarray, np.ndarray]:
    """Left and right boundary points, both running in the driving direction."""
    left, right = ll.left.points, ll.right.points
    if np.linalg.norm(left[0] - right[-1]) + np.linalg.norm(left[-1] - right[0]) < np.linalg.norm(
        left[0] - right[0]
    ) + np.linalg.norm(left[-1] - right[-1]):
        right = right[::-1]
    # driving direction: the left way must lie to the left
    direction = (left[-1] + right[-1]) - (left[0] + right[0])
    across = (left[0] + left[-1]) - (right[0] + right[-1])
    if direction[0] * across[1] - direction[1] * across[0] < 0:
        left, right = left[::-1], right[::-1]
    return left, right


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
        self, lanelet_map: LaneletMap, reference_lanelets: list[int] | None = None, connect_tol: float = 0.5
    ):
        self.map = lanelet_map
        self.tol = connect_tol
        self.bounds = {lid: _orient(ll) for lid, ll in lanelet_map.lanelets.items()}
        self._topology()
        self.reference_lanelets = (
            list(reference_lanelets) if reference_lanelets else self._longest_left_chain()
        )
        unknown = [i for i in self.reference_lanelets if i not in self.bounds]
        if unknown:
            raise DataError(
                f"reference lanelet {unknown[0]} is not in the map",
                file=lanelet_map.source,
                field="road.reference_lanelets",
            )
        pts = [self.bounds[i][0] for i in self.reference_lanelets]
        ref = np.vstack(
            [pts[0]]
            + [p[1:] if np.linalg.norm(p[0] - q[-1]) < self.tol else p for q, p in zip(pts[:-1], pts[1:])]
        )
        self.reference = Polyline(ref)
        self._index_lanes()
        self._build_locator()

    # -- topology --------------------------------------------------------------------------

    def _topology(self) -> None:
        by_right = {}
        for lid, ll in self.map.lanelets.items():
            by_right.setdefault(ll.right.id, []).append(lid)
        self.left_of = {}  # lanelet -> its left neighbour
        self.right_of = {}
        for lid, ll in self.map.lanelets.items():
            for other in by_right.get(ll.left.id, []):
                if other != lid:
                    self.left_of[lid] = other
                    self.right_of[other] = lid
        ids = list(self.bounds)
        starts = np.array([np.concatenate([self.bounds[i][0][0], self.bounds[i][1][0]]) for i in ids])
        ends = np.array([np.concatenate([self.bounds[i][0][-1], self.bounds[i][1][-1]]) for i in ids])
        gap = np.max(np.abs(ends[:, None, :] - starts[None, :, :]), axis=2)
        self.successors = {
            i: [ids[j] for j in np.flatnonzero(gap[a] < self.tol) if ids[j] != i] for a, i in enumerate(ids)
        }
        self.predecessors = {i: [] for i in ids}
        for i, succ in self.successors.items():
            for j in succ:
                self.predecessors[j].append(i)

    def _longest_left_chain(self) -> list[int]:
        leftmost = [i for i in self.bounds if i not in self.left_of]
        if not leftmost:
            raise DataError(
                "cannot find the road's left border: every lanelet has a left "
                "neighbour; name the reference lanelets in the config",
                file=self.map.source,
                field="road.reference_lanelets",
            )
        nxt = {}
        for i in leftmost:
            end = self.bounds[i][0][-1]
            cands = [j for j in leftmost if j != i and np.linalg.norm(self.bounds[j][0][0] - end) < self.tol]
            if cands:
                nxt[i] = cands[0]
        has_prev = set(nxt.values())
        best, best_len = [], -1.0
        for head in (i for i in leftmost if i not in has_prev):
            chain, seen = [head], {head}
            while chain[-1] in nxt and nxt[chain[-1]] not in seen:
                chain.append(nxt[chain[-1]])
                seen.add(chain[-1])
            length = sum(Polyline(self.bounds[i][0]).length for i in chain)
            if length > best_len:
                best, best_len = chain, length
        return best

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
        """Lanelet id of each point: the lanelet containing it, else the nearest one."""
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
            mi, mt = self._tree.query_nearest(pts[missing], return_distance=False)
            found[missing[mi]] = self._ids[mt]
        return found

    def lane_centre_d(self, lanelet: np.ndarray, s: np.ndarray) -> np.ndarray:
        out = np.full(len(s), np.nan)
        for lid in np.unique(lanelet):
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
        lane = np.vectorize(self.lane_of.get, otypes=[np.int64])(lanelet)
        kind = np.vectorize(self.kind_of.get, otypes=[object])(lanelet)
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
