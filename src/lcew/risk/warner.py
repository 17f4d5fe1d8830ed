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

from lcew.data.roi import RoiConfig, in_roi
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
        self._keep = cfg.obs_frames + cfg.mi.window - 1
        self._hist: dict[int, deque] = {}
        # MI cache: a slot per present vehicle; ring over the last obs_frames frames
        self._slot: dict[int, int] = {}
        self._free: list[int] = []
        self._mi = np.zeros((cfg.obs_frames, 0, 0), dtype=np.float32)
        self._known = np.zeros((cfg.obs_frames, 0, 0), dtype=bool)
        self.last_roi: dict[int, np.ndarray] = {}          # ego -> member ids (ego first)

    @property
    def history_frames(self) -> int:
        """Frames of history a full prediction uses (observation + MI look-back)."""
        return self._keep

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
            if vid not in present:          # left the scene: forget it, free its MI slot
                del self._hist[vid]
                slot = self._slot.pop(vid)
                self._known[:, slot, :] = self._known[:, :, slot] = False
                self._free.append(slot)
        for vid, s, d in zip(states["track_id"].astype(int), states["s"], states["d"]):
            if vid not in self._hist:
                self._hist[vid] = deque(maxlen=self._keep)
                self._slot[vid] = self._free.pop() if self._free else self._grow()
            self._hist[vid].append((self.frame, s, d))
        # the ring entry of this frame now holds nothing
        self._known[self.frame % self.cfg.obs_frames] = False

    def _grow(self) -> int:
        n = self._mi.shape[1]
        size = max(64, 2 * n)
        for name, dtype in (("_mi", np.float32), ("_known", bool)):
            old = getattr(self, name)
            new = np.zeros((self.cfg.obs_frames, size, size), dtype=dtype)
            new[:, :n, :n] = old
            setattr(self, name, new)
        self._free.extend(range(size - 1, n, -1))
        return n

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
        slots = np.array([self._slot[int(v)] for v in union])
        ring = (self.frame - t_obs + 1 + np.arange(t_obs)) % t_obs        # oldest first
        col = {int(v): k for k, v in enumerate(union)}
        used = np.zeros((len(union), len(union)), dtype=bool)
        for ids in rois:
            idx = np.array([col[int(v)] for v in ids])
            used[idx[:, None], idx[None, :]] = True
        known = self._known[ring][:, slots][:, :, slots]
        need = used[None] & ~known & np.triu(np.ones_like(used), 1)[None]
        if need.any():
            pos, valid = self._positions(union, t_obs + w - 1)
            fresh = mi_adjacency(pos, valid, np.arange(w - 1, w - 1 + t_obs), self.cfg.mi, need=need)
            t, i, j = np.nonzero(need)
            for a, b in ((i, j), (j, i)):
                self._mi[ring[t], slots[a], slots[b]] = fresh[t, a, b]
                self._known[ring[t], slots[a], slots[b]] = True
        out = []
        for ids in rois:
            sl = np.array([self._slot[int(v)] for v in ids])
            out.append(self._mi[ring][:, sl][:, :, sl].astype(np.float64))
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
        cols = {c: states[c].to_numpy() for c in STATE_COLUMNS}
        row_of = {int(v): r for r, v in enumerate(cols["track_id"])}
        e = np.array([row_of[ego] for ego in egos])
        inside = in_roi(cols["s"][None, :] - cols["s"][e, None],
                        cols["lane"][None, :] - cols["lane"][e, None],
                        cols["length"][None, :].astype(float), cols["length"][e, None].astype(float),
                        cols["v_s"][e, None].astype(float), self.cfg.roi)
        inside[np.arange(len(e)), e] = False
        rois, states_of = [], []
        for k, ego in enumerate(egos):
            members = np.flatnonzero(inside[k])
            rows = np.concatenate([[e[k]], members[np.argsort(cols["s"][members], kind="stable")]])
            ids = cols["track_id"][rows].astype(int)
            rois.append(ids)
            states_of.append(RoiState(ids, *(cols[c][rows].astype(float) for c in
                                             ("s", "d", "v_s", "v_d", "psi_rel", "length", "width")),
                                      lane=cols["lane"][rows]))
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
