"""Offline evaluation of warnings on the test split: OBB on the predicted futures against OBB
on the true futures (a true "collision" is an overlap of the eq. 5 boxes, i.e. a THW-buffer
violation, within the horizon).

Per warner (each trained model at the warning horizon, the constant-velocity predictor, and
the TTC warner at t0): the confusion counts, precision, recall, the lead time of true positives
(time from the warning at t0 to the true first overlap) and the share of true positives whose
front/rear location matches the truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lcew.data.samples import sample_windows
from lcew.models.baselines import constant_velocity
from lcew.models.data import bucketed_batches, load_samples
from lcew.risk.warnings import DT, RoiState, WarningConfig, lcew_warning, ttc_warning

STATE_AT_T0 = ("v_s", "v_d", "psi_rel", "length", "width", "lane")


def _states_at_t0(extracted_dir: Path, sample_ids: np.ndarray) -> dict[int, np.ndarray]:
    tracks = pd.read_parquet(extracted_dir / "tracks.parquet",
                             columns=["scene", "track_id", "frame_id", *STATE_AT_T0])
    samples = pd.read_parquet(extracted_dir / "samples.parquet")
    samples = samples[samples["sample_id"].isin(sample_ids)]
    agents = pd.read_parquet(extracted_dir / "sample_agents.parquet")
    agents = agents[agents["sample_id"].isin(sample_ids)]
    win = sample_windows(tracks, samples, agents, before=0, after=0, columns=STATE_AT_T0)
    ids = agents.sort_values(["sample_id", "agent"]).groupby("sample_id")["track_id"].apply(np.asarray)
    return {int(sid): (ids.loc[sid], win.sample(k)[0][:, 0, :])
            for k, sid in enumerate(win.sample_ids)}


def evaluate_warnings(predictors: dict[str, tuple[object, str]], extracted_dir: Path,
                      adjacency_file: Path, horizon: int, cfg: WarningConfig) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``predictors``: name -> (model or None for constant velocity, kernel for its adjacency).

    Returns the per-sample decisions and the summary table (one row per warner).
    """
    rows, ttc_rows = [], []
    states = None
    rois: dict[int, RoiState] = {}
    truth: dict[int, object] = {}
    for name, (model, kernel) in predictors.items():
        test = load_samples(extracted_dir, adjacency_file, kernel, horizon, splits=("test",))["test"]
        if states is None:
            states = _states_at_t0(Path(extracted_dir), test.sample_id)
        order = {int(s): i for i, s in enumerate(test.sample_id)}
        preds = {}
        for b in bucketed_batches(test, 32, seed=0):
            with torch.no_grad():
                if model is None:
                    out = constant_velocity(b["x"], horizon)
                else:
                    out = model(b["x"], b["a"], b["mask"])
            for k, sid in enumerate(b["sample_id"].tolist()):
                n = test.n_agents[order[sid]]
                preds[sid] = out[k, :, :, :n].numpy().transpose(2, 1, 0)      # (N, F, 2)
        for sid in map(int, test.sample_id):
            i = order[sid]
            if sid not in rois:     # the ROI, its true outcome and the TTC warner: once per sample
                ids, st = states[sid]
                origin = test.origin[i]
                rois[sid] = RoiState(ids, origin[:, 0].astype(float), origin[:, 1].astype(float),
                                     *(st[:, c].astype(float) for c in range(5)),
                                     lane=st[:, 5].astype(int))
                truth[sid] = lcew_warning(rois[sid], test.fut[i] + origin[:, None], cfg.thw_buffer_s)
                ttc_rows.append(_row("ttc", sid, ttc_warning(rois[sid], cfg.ttc_threshold_s,
                                                              cfg.v_lat_threshold), truth[sid]))
            pred = lcew_warning(rois[sid], preds[sid] + test.origin[i][:, None], cfg.thw_buffer_s)
            rows.append(_row(name, sid, pred, truth[sid]))
    rows += ttc_rows
    per_sample = pd.DataFrame(rows)
    return per_sample, summarize_warnings(per_sample)


def _row(name, sid, pred, true) -> dict:
    return {"warner": name, "sample_id": sid, "warn": pred.warn, "true_collision": true.warn,
            "pred_frame": pred.first_frame, "true_frame": true.first_frame,
            "pred_location": pred.location, "true_location": true.location,
            "pred_direct": pred.direct, "true_direct": true.direct}


def summarize_warnings(per_sample: pd.DataFrame) -> pd.DataFrame:
    out = []
    for name, g in per_sample.groupby("warner", sort=False):
        tp = int((g["warn"] & g["true_collision"]).sum())
        fp = int((g["warn"] & ~g["true_collision"]).sum())
        fn = int((~g["warn"] & g["true_collision"]).sum())
        tn = int((~g["warn"] & ~g["true_collision"]).sum())
        hits = g[g["warn"] & g["true_collision"]]
        out.append({"warner": name, "tp": tp, "fp": fp, "fn": fn, "tn": tn,
                    "precision": tp / (tp + fp) if tp + fp else np.nan,
                    "recall": tp / (tp + fn) if tp + fn else np.nan,
                    "lead_time_s_mean": float(hits["true_frame"].mean() * DT) if tp else np.nan,
                    "location_match": float((hits["pred_location"] == hits["true_location"]).mean())
                    if tp else np.nan})
    return pd.DataFrame(out)
