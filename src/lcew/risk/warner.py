"""The online warner: fed one frame of vehicle states at a time, it returns the warnings of
the egos it is asked about (paper §2.2, steps 1-5).

It keeps each vehicle's recent history, the ROI of each asked ego (recomputed every frame,
so vehicles appear and disappear), the MI adjacency per vehicle pair and frame (only entries
not yet known are computed: after warm-up, just the newest ``A_t``), and runs the predictor
once per frame batched over all egos. Vehicles with a shorter history than ``obs_frames`` are
kept: their missing early positions repeat the earliest known one (no motion), and MI gets
0 weight until the look-back has ``mi.min_samples`` samples.

States are road-frame rows: ``track_id, s, d, v_s, v_d, psi_rel, length, width, lane``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np
import pandas as pd
import torch

from lcew.data.roi import RoiConfig, roi_membership
from lcew.errors import DataError
from lcew.kernels.adjacency import MiConfig, adjacency, mi_adjacency, normalize
from lcew.models.data import pad_batch
from lcew.risk.warnings import RoiState, Warning, WarningConfig, decide

STATE_COLUMNS = ("track_id", "s", "d", "v_s", "v_d", "psi_rel", "length", "width", "lane")

#: predictor(x (B, 2, T, N), a (B, T, N, N), mask (B, N)) -> future (B, 2, F, N), relative to
#: each vehicle's last observed position
Predictor = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class WarnerConfig:
    obs_frames: int = 20
    horizon: int = 20             # 2 s (paper §4)
    kernel: str = "mi"
    roi: RoiConfig = field(default_factory=RoiConfig)
    mi: MiConfig = field(default_factory=MiConfig)
    warning: WarningConfig = field(default_factory=WarningConfig)


class Warner:
    def __init__(self, cfg: WarnerConfig, predictor: Predictor | None = None):
        if cfg.warning.kind == "lcew" and predictor is None:
            raise DataError("the lcew warner needs a predictor", field="predictor")
        self.cfg = cfg
        self.predictor = predictor
        self.frame = 0
        keep = cfg.obs_frames + cfg.mi.window - 1
        self._hist: dict[int, deque] = {}
        self._keep = keep
        self._mi: dict[tuple[int, int, int], float] = {}   # (i, j, frame) -> MI, i < j
        self.last_roi: dict[int, np.ndarray] = {}          # ego -> member ids (ego first)

    # -- state ----------------------------------------------------------------------------

    def _validate(self, states: pd.DataFrame) -> pd.DataFrame:
        missing = [c for c in STATE_COLUMNS if c not in states.columns]
        if missing:
            raise DataError(f"frame states lack column(s) {', '.join(missing)}", field=missing[0])
        num = states[[c for c in STATE_COLUMNS if c != "track_id"]].to_numpy(dtype=float)
        bad = ~np.isfinite(num)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise DataError(f"vehicle {states['track_id'].iloc[r]} has a non-finite "
                            f"{STATE_COLUMNS[c + 1]} at frame {self.frame}", row=int(r),
                            field=STATE_COLUMNS[c + 1])
        for col in ("length", "width"):
            small = states[col].to_numpy(dtype=float) <= 0
            if small.any():
                r = int(np.flatnonzero(small)[0])
                raise DataError(f"vehicle {states['track_id'].iloc[r]} has {col} "
                                f"{states[col].iloc[r]}: must be > 0", row=r, field=col)
        if states["track_id"].duplicated().any():
            raise DataError("a vehicle appears twice in one frame", field="track_id")
        return states

    def _update_history(self, states: pd.DataFrame) -> None:
        present = set(states["track_id"].astype(int))
        for vid in list(self._hist):
            if vid not in present:          # left the scene: forget it
                del self._hist[vid]
        for vid, s, d in zip(states["track_id"].astype(int), states["s"], states["d"]):
            self._hist.setdefault(vid, deque(maxlen=self._keep)).append((self.frame, s, d))
        horizon = self.frame - self.cfg.obs_frames
        if len(self._mi) > 50_000:          # drop MI entries no sample can use any more
            self._mi = {k: v for k, v in self._mi.items() if k[2] > horizon}

    def _positions(self, ids: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
        """(N, frames, 2) positions up to the current frame, padded at the start, + validity."""
        pos = np.zeros((len(ids), frames, 2))
        valid = np.zeros((len(ids), frames), dtype=bool)
        for r, vid in enumerate(ids):
            h = list(self._hist[int(vid)])[-frames:]
            arr = np.array([(s, d) for _, s, d in h])
            pos[r, frames - len(h):] = arr
            pos[r, :frames - len(h)] = arr[0]
            valid[r, frames - len(h):] = True
        return pos, valid

    # -- adjacency ------------------------------------------------------------------------

    def _mi_sequences(self, rois: list[np.ndarray]) -> list[np.ndarray]:
        """MI adjacency (T_obs, N, N) per ROI, computing only the unknown (pair, frame) entries."""
        t_obs, w = self.cfg.obs_frames, self.cfg.mi.window
        union = np.unique(np.concatenate(rois))
        col = {int(v): k for k, v in enumerate(union)}
        frames = self.frame - t_obs + 1 + np.arange(t_obs)
        need = np.zeros((t_obs, len(union), len(union)), dtype=bool)
        for ids in rois:
            idx = np.array([col[int(v)] for v in ids])
            need[:, idx[:, None], idx[None, :]] = True
        need &= np.triu(np.ones((len(union), len(union)), dtype=bool), 1)[None]
        for t, i, j in zip(*np.nonzero(need)):
            if (int(union[i]), int(union[j]), int(frames[t])) in self._mi:
                need[t, i, j] = False
        if need.any():
            pos, valid = self._positions(union, t_obs + w - 1)
            steps = np.arange(w - 1, w - 1 + t_obs)
            fresh = mi_adjacency(pos, valid, steps, self.cfg.mi, need=need)
            for t, i, j in zip(*np.nonzero(need)):
                self._mi[(int(union[i]), int(union[j]), int(frames[t]))] = float(fresh[t, i, j])
        out = []
        for ids in rois:
            n = len(ids)
            a = np.zeros((t_obs, n, n))
            for p in range(n):
                for q in range(p + 1, n):
                    i, j = sorted((int(ids[p]), int(ids[q])))
                    vals = [self._mi[(i, j, int(f))] for f in frames]
                    a[:, p, q] = a[:, q, p] = vals
            out.append(a)
        return out

    # -- the step -------------------------------------------------------------------------

    def step(self, states: pd.DataFrame, egos: Iterable[int]) -> dict[int, Warning]:
        """Advance one frame; returns a warning per asked ego that is present in ``states``."""
        self.frame += 1
        states = self._validate(states).reset_index(drop=True)
        self._update_history(states)
        egos = [int(e) for e in egos if int(e) in self._hist]
        if not egos:
            return {}
        table = states.assign(scene="live", frame_id=self.frame)
        events = pd.DataFrame({"event_id": np.arange(len(egos)), "scene": "live",
                               "track_id": egos, "start_frame": self.frame, "end_frame": self.frame})
        roi = roi_membership(table, events, self.cfg.roi)
        by_id = states.set_index("track_id")
        rois, states_of = [], []
        for k, ego in enumerate(egos):
            members = roi[roi["event_id"] == k]
            ids = np.concatenate([[ego], members.loc[~members["is_ego"], "track_id"].to_numpy()]).astype(int)
            rows = by_id.loc[ids]
            rois.append(ids)
            states_of.append(RoiState(ids, *(rows[c].to_numpy(dtype=float) for c in
                                             ("s", "d", "v_s", "v_d", "psi_rel", "length", "width")),
                                      lane=rows["lane"].to_numpy()))
            self.last_roi[ego] = ids
        futures = self._predict(rois) if self.cfg.warning.kind == "lcew" else [None] * len(egos)
        return {ego: decide(self.cfg.warning, st, fut)
                for ego, st, fut in zip(egos, states_of, futures)}

    def _predict(self, rois: list[np.ndarray]) -> list[np.ndarray]:
        t_obs = self.cfg.obs_frames
        if self.cfg.kernel == "mi":
            adjs = self._mi_sequences(rois)
        obs, adj, origins = [], [], []
        for k, ids in enumerate(rois):
            pos, valid = self._positions(ids, t_obs)
            if self.cfg.kernel != "mi":
                a = adjacency(self.cfg.kernel, pos, valid, np.arange(t_obs))
            else:
                a = adjs[k]
            last = pos[:, -1]
            obs.append((pos - last[:, None]).astype(np.float32))
            adj.append(normalize(a).astype(np.float32))
            origins.append(last)
        dummy = [np.zeros((len(o), self.cfg.horizon, 2), dtype=np.float32) for o in obs]
        b = pad_batch(obs, dummy, adj)
        with torch.no_grad():
            pred = self.predictor(b["x"], b["a"], b["mask"]).numpy()       # (B, 2, F, N)
        return [pred[k, :, :, :len(ids)].transpose(2, 1, 0) + origins[k][:, None]
                for k, ids in enumerate(rois)]
