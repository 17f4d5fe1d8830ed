"""The online warner: fed one frame of vehicle states at a time, it returns the warnings of
the egos it is asked about (paper §2.2, steps 1-5).

It keeps each vehicle's recent history, the ROI of each asked ego (recomputed every frame,
so vehicles appear and disappear), the MI adjacency per vehicle pair and frame (only entries
not yet known are computed: after warm-up, just the newest ``A_t``), and runs the predictor
once per frame batched over all egos. Vehicles with a shorter history than ``obs_frames`` are
kept: their missing early positions repeat the earliest known one (no motion), and MI gets
0 weight until the look-back has ``mi.min_samples`` samples.

States are road-frame columns: ``track_id, s, d, v_s, v_d, psi_rel, length, width, lane``,
as a mapping of column -> 1-D array (the fast path) or a DataFrame.

Per-step cost is bounded by array operations, with no per-vehicle Python loop: each present
vehicle owns a *slot*, and its history (a ring over the last ``obs_frames + mi.window``
frames: the observation and the MI look-back) and its MI cache entries (a ring over the
last ``obs_frames`` frames) are rows of slot-indexed arrays; ids map to slots by a sorted-array lookup.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd
import torch

from lcew.data.roi import RoiConfig, in_roi
from lcew.errors import DataError
from lcew.kernels.adjacency import (
    MI_KERNELS,
    MiConfig,
    adjacency,
    mi_config_for,
    mi_entries,
    mi_lookback,
    mi_signal,
    normalize,
)
from lcew.models.data import pad_batch
from lcew.risk.warnings import PREDICTIVE_KINDS, RoiState, WarningConfig, WarningDecision, decide_many

STATE_COLUMNS = ("track_id", "s", "d", "v_s", "v_d", "psi_rel", "length", "width", "lane")
_NUMERIC = STATE_COLUMNS[1:]

#: predictor(x (B, 2, T, N), a (B, T, N, N), mask (B, N)) -> future (B, 2, F, N), relative to
#: each vehicle's last observed position
Predictor = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True, kw_only=True)
class WarnerConfig:
    obs_frames: int
    horizon: int  # 2 s (paper §4)
    kernel: str | None  # None: the predictor reads no adjacency (constant velocity): none is built
    roi: RoiConfig
    mi: MiConfig
    warning: WarningConfig


class Warner:
    def __init__(self, cfg: WarnerConfig, predictor: Predictor | None = None, profile: bool = False):
        if cfg.warning.kind in PREDICTIVE_KINDS and predictor is None:
            raise DataError(f"the {cfg.warning.kind} warner needs a predictor", field="predictor")
        self.cfg = cfg
        self.predictor = predictor
        # the MI settings of the model's kernel (its signal), once: not per step
        self._mi_cfg = mi_config_for(cfg.kernel, cfg.mi) if cfg.kernel in MI_KERNELS else cfg.mi
        self.frame = 0
        self._keep = cfg.obs_frames + mi_lookback(cfg.mi)
        self._cap = 0
        self._hist = np.zeros((self._keep, 0, 2))  # (ring frame, slot, s/d)
        self._hvalid = np.zeros((self._keep, 0), dtype=bool)
        self._mi = np.zeros((cfg.obs_frames, 0, 0), dtype=np.float32)
        self._known = np.zeros((cfg.obs_frames, 0, 0), dtype=bool)
        self._ids = np.zeros(0, dtype=np.int64)  # present ids, sorted
        self._slots = np.zeros(0, dtype=np.int64)  # their slots
        self._free = np.zeros(0, dtype=np.int64)  # free slots (a stack, top last)
        self.last_roi: dict[int, np.ndarray] = {}  # ego -> member ids (ego first)
        #: with ``profile``: seconds of the last step per part (mi, model, decide, total)
        self.profile = profile
        self.last_timing: dict[str, float] = {}

    @property
    def history_frames(self) -> int:
        """Frames of history a full prediction uses (observation + MI look-back)."""
        return self._keep

    # -- state ----------------------------------------------------------------------------

    def _columns(self, states) -> dict[str, np.ndarray]:
        """The frame as validated 1-D arrays (numpy only)."""
        if isinstance(states, pd.DataFrame):
            missing = [c for c in STATE_COLUMNS if c not in states.columns]
            get = states.__getitem__
        elif isinstance(states, Mapping):
            missing = [c for c in STATE_COLUMNS if c not in states]
            get = states.__getitem__
        else:
            raise DataError(
                f"frame states must be a mapping of columns or a DataFrame, got {type(states).__name__}",
                field="states",
            )
        if missing:
            raise DataError(f"frame states lack column(s) {', '.join(missing)}", field=missing[0])
        cols = {c: np.asarray(get(c)) for c in STATE_COLUMNS}
        cols["track_id"] = cols["track_id"].astype(np.int64, copy=False)
        num = np.stack([cols[c].astype(np.float64, copy=False) for c in _NUMERIC])
        bad = ~np.isfinite(num)
        if bad.any():
            c, r = np.argwhere(bad)[0]
            raise DataError(
                f"vehicle {cols['track_id'][r]} has a non-finite {_NUMERIC[c]} at frame {self.frame}",
                row=int(r),
                field=_NUMERIC[c],
            )
        for col in ("length", "width"):
            small = num[_NUMERIC.index(col)] <= 0
            if small.any():
                r = int(np.flatnonzero(small)[0])
                raise DataError(
                    f"vehicle {cols['track_id'][r]} has {col} "
                    f"{float(num[_NUMERIC.index(col), r])}: must be > 0",
                    row=r,
                    field=col,
                )
        for k, c in enumerate(_NUMERIC):
            cols[c] = num[k] if c != "lane" else cols["lane"].astype(np.int64, copy=False)
        return cols

    def _update_history(self, ids: np.ndarray, s: np.ndarray, d: np.ndarray) -> None:
        order = np.argsort(ids, kind="stable")
        sid = ids[order]
        if len(sid) > 1 and (sid[1:] == sid[:-1]).any():
            dup = int(sid[1:][sid[1:] == sid[:-1]][0])
            raise DataError(f"vehicle {dup} appears twice in frame {self.frame}", field="track_id")
        at = np.searchsorted(self._ids, sid)
        found = np.zeros(len(sid), dtype=bool)
        inside = at < len(self._ids)
        found[inside] = self._ids[at[inside]] == sid[inside]
        # vehicles that left the scene: forget them, free their slots
        gone = ~np.isin(self._ids, sid, assume_unique=True)
        if gone.any():
            freed = self._slots[gone]
            self._known[:, freed, :] = False
            self._known[:, :, freed] = False
            self._hvalid[:, freed] = False
            self._free = np.concatenate([self._free, freed[::-1]])
        slots = np.empty(len(sid), dtype=np.int64)
        slots[found] = self._slots[at[found]]
        n_new = int((~found).sum())
        if n_new:
            while len(self._free) < n_new:
                self._grow()
            slots[~found] = self._free[len(self._free) - n_new :][::-1]
            self._free = self._free[: len(self._free) - n_new]
        self._ids, self._slots = sid, slots
        r = self.frame % self._keep
        self._hvalid[r] = False
        row_slots = np.empty(len(ids), dtype=np.int64)
        row_slots[order] = slots
        self._hist[r, row_slots, 0] = s
        self._hist[r, row_slots, 1] = d
        self._hvalid[r, row_slots] = True
        # the ring entry of this frame now holds nothing
        self._known[self.frame % self.cfg.obs_frames] = False

    def _grow(self) -> None:
        n = self._cap
        size = max(64, 2 * n)
        hist = np.zeros((self._keep, size, 2))
        hist[:, :n] = self._hist
        hvalid = np.zeros((self._keep, size), dtype=bool)
        hvalid[:, :n] = self._hvalid
        self._hist, self._hvalid = hist, hvalid
        for name, dtype in (("_mi", np.float32), ("_known", bool)):
            old = getattr(self, name)
            new = np.zeros((self.cfg.obs_frames, size, size), dtype=dtype)
            new[:, :n, :n] = old
            setattr(self, name, new)
        self._free = np.concatenate([np.arange(size - 1, n - 1, -1), self._free])
        self._cap = size

    def _slot_of(self, ids: np.ndarray) -> np.ndarray:
        return self._slots[np.searchsorted(self._ids, np.asarray(ids, dtype=np.int64))]

    def _positions(self, ids: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
        """(N, frames, 2) positions up to the current frame, padded at the start, + validity."""
        slots = self._slot_of(ids)
        ring = (self.frame - frames + 1 + np.arange(frames)) % self._keep
        pos = self._hist[ring][:, slots].transpose(1, 0, 2)  # (N, frames, 2)
        valid = self._hvalid[ring][:, slots].T
        first = np.argmax(valid, axis=1)  # histories are contiguous
        idx = np.maximum(np.arange(frames)[None, :], first[:, None])
        return np.take_along_axis(pos, idx[:, :, None], axis=1), valid

    # -- adjacency ------------------------------------------------------------------------

    def _mi_sequences(
        self,
        rois: list[np.ndarray],
        union: np.ndarray | None = None,
        union_pos: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> list[np.ndarray]:
        """MI adjacency (T_obs, N, N) per ROI, computing only the unknown (pair, frame) entries."""
        t_obs, back = self.cfg.obs_frames, mi_lookback(self.cfg.mi)
        if union is None:
            union = np.unique(np.concatenate(rois))
        slots = self._slot_of(union)
        ring = (self.frame - t_obs + 1 + np.arange(t_obs)) % t_obs  # oldest first
        cols = [np.searchsorted(union, ids) for ids in rois]
        used = np.zeros((len(union), len(union)), dtype=bool)
        for idx in cols:
            used[idx[:, None], idx[None, :]] = True
        known = self._known[ring][:, slots][:, :, slots]  # chained takes: 5x faster
        need = used[None] & ~known & np.triu(np.ones_like(used), 1)[None]
        ti, ii, jj = np.nonzero(need)
        if len(ti):
            pos, valid = union_pos if union_pos is not None else self._positions(union, t_obs + back)
            mi_cfg = self._mi_cfg
            sig, sig_valid = mi_signal(pos, valid, mi_cfg.signal)
            fresh = mi_entries(sig, sig_valid, np.arange(back, back + t_obs), ti, ii, jj, mi_cfg, keys=union)
            for a, b in ((ii, jj), (jj, ii)):
                self._mi[ring[ti], slots[a], slots[b]] = fresh
                self._known[ring[ti], slots[a], slots[b]] = True
        full = self._mi[ring][:, slots][:, :, slots]
        return [full[:, idx][:, :, idx].astype(np.float64) for idx in cols]

    # -- the step -------------------------------------------------------------------------

    def step(self, states, egos: Iterable[int]) -> dict[int, WarningDecision]:
        """Advance one frame; returns a warning per asked ego that is present in ``states``."""
        self.frame += 1
        clock = time.perf_counter if self.profile else None
        t_start = clock() if clock else 0.0
        self.last_timing = {"mi": 0.0, "model": 0.0, "decide": 0.0}
        cols = self._columns(states)
        ids = cols["track_id"]
        self._update_history(ids, cols["s"], cols["d"])
        egos = np.asarray(list(egos), dtype=np.int64)
        if not len(egos) or not len(ids):
            return {}
        order = np.argsort(ids, kind="stable")
        at = np.clip(np.searchsorted(ids[order], egos), 0, len(ids) - 1)
        present = ids[order][at] == egos
        egos, e = egos[present], order[at[present]]  # e: the egos' rows
        if not len(egos):
            return {}
        inside = in_roi(
            cols["s"][None, :] - cols["s"][e, None],
            cols["lane"][None, :] - cols["lane"][e, None],
            cols["length"][None, :],
            cols["length"][e, None],
            cols["v_s"][e, None],
            self.cfg.roi,
        )
        inside[np.arange(len(e)), e] = False
        by_s = np.argsort(cols["s"], kind="stable")
        rois, states_of = [], []
        for k, ego in enumerate(egos.tolist()):
            members = by_s[inside[k, by_s]]  # ROI members ordered by s
            rows = np.concatenate([[e[k]], members])
            rois.append(ids[rows])
            states_of.append(
                RoiState(
                    ids[rows],
                    *(cols[c][rows] for c in ("s", "d", "v_s", "v_d", "psi_rel", "length", "width")),
                    lane=cols["lane"][rows],
                )
            )
            self.last_roi[ego] = ids[rows]
        if self.cfg.warning.kind in PREDICTIVE_KINDS:
            futures, pasts = self._predict(rois)
        else:
            futures = pasts = [None] * len(egos)
        t_decide = clock() if clock else 0.0
        decisions = decide_many(self.cfg.warning, states_of, futures, pasts, self.frame)
        out = dict(zip(egos.tolist(), decisions))
        if clock:
            t_end = clock()
            self.last_timing["decide"] = t_end - t_decide
            self.last_timing["total"] = t_end - t_start
        return out

    def _predict(self, rois: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Predicted futures (N, F, 2) per ROI, and the observed positions of the warning's
        look-back before the current frame (N, P, 2)."""
        t_obs = self.cfg.obs_frames
        n_past = min(self.cfg.warning.lookback_frames, t_obs - 1)
        union = np.unique(np.concatenate(rois))
        frames = t_obs + mi_lookback(self.cfg.mi) if self.cfg.kernel in MI_KERNELS else t_obs
        union_pos = self._positions(union, frames)
        clock = time.perf_counter if self.profile else None
        if self.cfg.kernel in MI_KERNELS:
            t0 = clock() if clock else 0.0
            adjs = self._mi_sequences(rois, union, union_pos)
            if clock:
                self.last_timing["mi"] = clock() - t0
        obs, adj, origins, pasts = [], [], [], []
        for k, ids in enumerate(rois):
            at = np.searchsorted(union, ids)
            pos, valid = union_pos[0][at, -t_obs:], union_pos[1][at, -t_obs:]
            pasts.append(pos[:, t_obs - 1 - n_past : t_obs - 1])
            if self.cfg.kernel in MI_KERNELS:
                adj.append(normalize(adjs[k]).astype(np.float32))
            elif self.cfg.kernel is not None:
                a = adjacency(self.cfg.kernel, pos, valid, np.arange(t_obs))
                adj.append(normalize(a).astype(np.float32))
            last = pos[:, -1]
            obs.append((pos - last[:, None]).astype(np.float32))
            origins.append(last)
        dummy = [np.zeros((len(o), self.cfg.horizon, 2), dtype=np.float32) for o in obs]
        b = pad_batch(obs, dummy, adj if self.cfg.kernel is not None else None)
        t0 = clock() if clock else 0.0
        with torch.inference_mode():  # no autograd bookkeeping at all: 20 % of the forward pass here
            pred = self.predictor(b["x"], b["a"], b["mask"]).numpy()  # (B, 2, F, N)
        if clock:
            self.last_timing["model"] = clock() - t0
        futures = [
            pred[k, :, :, : len(ids)].transpose(2, 1, 0) + origins[k][:, None] for k, ids in enumerate(rois)
        ]
        return futures, pasts
