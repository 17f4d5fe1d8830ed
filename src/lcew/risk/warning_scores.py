"""Offline evaluation of warnings on the test split, with the one conflict definition of
:func:`lcew.risk.warnings.pair_conflicts` on both sides: onsets on the predicted futures
against onsets on the true futures of the same ROI pairs.

* **pair level**: a predicted onset (pair, frame) is a true positive when the same pair has a
  true onset within ``match_tolerance_frames`` of it; unmatched predicted onsets are false
  positives, unmatched true onsets false negatives; pairs with neither are true negatives.
  Pairs already in conflict (ongoing in the truth) are no candidates at all.
* **ego level** (what the driver sees): the sample warns when any pair has a predicted onset;
  it is positive when any pair has a true onset. Lead time = the first true onset after t0;
  timing error = predicted minus true first onset; location match = front/rear agree.
* both levels overall and per Table 1 class of the pair (direct / indirect-forward /
  indirect-rear); prevalence and true negatives always reported.
* the TTC warner decides at t0 without a frame: its warning is an onset of its pair (the ego
  and the triggering vehicle) that matches a true onset of that pair at any frame.
* precision-recall points: the predictors over ``pr_thw_buffers`` (the truth keeps the
  configured buffer) and the TTC warner over ``pr_ttc_thresholds``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lcew.data.roi import RISK_CLASSES as RISK_STRATA
from lcew.data.samples import sample_windows
from lcew.models.baselines import constant_velocity
from lcew.models.data import bucketed_batches, load_samples
from lcew.risk.warnings import DT, RoiState, WarningConfig, pair_classes, pair_conflicts, ttc_warning

#: state columns read at t0 for each sample agent
STATE_AT_T0 = ("v_s", "v_d", "psi_rel", "length", "width", "lane")


@dataclasses.dataclass
class SampleScene:
    """What the warnings of one test sample are computed from."""

    roi: RoiState
    past: np.ndarray  # (N, P, 2) observed positions before t0
    true: np.ndarray  # (N, F, 2) true future positions
    classes: np.ndarray  # (pairs,) Table 1 class of each pair
    truth_onset: np.ndarray  # (pairs,) true onset frame, 0 none
    truth_ongoing: np.ndarray


def _states_at_t0(extracted_dir: Path, sample_ids: np.ndarray) -> dict[int, tuple[np.ndarray, dict]]:
    tracks = pd.read_parquet(
        extracted_dir / "tracks.parquet", columns=["scene", "track_id", "frame_id", *STATE_AT_T0]
    )
    samples = pd.read_parquet(extracted_dir / "samples.parquet")
    samples = samples[samples["sample_id"].isin(sample_ids)]
    agents = pd.read_parquet(extracted_dir / "sample_agents.parquet")
    agents = agents[agents["sample_id"].isin(sample_ids)]
    win = sample_windows(tracks, samples, agents, before=0, after=0, columns=STATE_AT_T0)
    ids = agents.sort_values(["sample_id", "agent"]).groupby("sample_id")["track_id"].apply(np.asarray)
    out = {}
    for k, sid in enumerate(win.sample_ids):
        values = win.sample(k)[0][:, 0, :]
        out[int(sid)] = (ids.loc[sid], {c: values[:, n] for n, c in enumerate(STATE_AT_T0)})
    return out


def _predictions(model, test, horizon: int, batch_size: int = 32) -> dict[int, np.ndarray]:
    """Predicted future positions relative to each agent's last observed one, per sample."""
    order = {int(s): i for i, s in enumerate(test.sample_id)}
    preds = {}
    for b in bucketed_batches(test, batch_size, seed=0):
        with torch.no_grad():
            out = constant_velocity(b["x"], horizon) if model is None else model(b["x"], b["a"], b["mask"])
        for k, sid in enumerate(b["sample_id"].tolist()):
            n = test.n_agents[order[sid]]
            preds[sid] = out[k, :, :, :n].numpy().transpose(2, 1, 0)  # (N, F, 2)
    return preds


def _onsets(scene: SampleScene, future: np.ndarray, cfg: WarningConfig):
    now = np.stack([scene.roi.s, scene.roi.d], axis=-1)[:, None]
    paths = np.concatenate([scene.past, now, future], axis=1)
    r = scene.roi
    return pair_conflicts(paths, scene.past.shape[1], r.length, r.width, r.psi_rel, r.v_s, r.lane, cfg)


def _location(paths_now: np.ndarray, pair: tuple[int, int], future: np.ndarray | None, frame: int) -> str:
    a, b = pair
    pos = paths_now if future is None else future[:, frame - 1]
    where = pos[b if a == 0 else a, 0] if (a == 0 or b == 0) else 0.5 * (pos[a, 0] + pos[b, 0])
    return "front" if where > pos[0, 0] else "rear"


def _pair_rows(
    warner: str, sid: int, scene: SampleScene, pred_onset: np.ndarray, tol: int, any_frame: bool = False
) -> pd.DataFrame:
    """One row per candidate pair (not ongoing in the truth) of one sample."""
    cand = ~scene.truth_ongoing
    t, p = scene.truth_onset[cand], pred_onset[cand]
    close = np.ones(len(t), dtype=bool) if any_frame else np.abs(p - t) <= tol
    return pd.DataFrame(
        {
            "warner": warner,
            "sample_id": sid,
            "pair": np.flatnonzero(cand),
            "stratum": scene.classes[cand],
            "true_frame": t,
            "pred_frame": p,
            "matched": (t > 0) & (p > 0) & close,
        }
    )


def _ego_row(
    warner: str,
    sid: int,
    scene: SampleScene,
    pred_onset: np.ndarray,
    pairs: np.ndarray,
    pred_future: np.ndarray | None,
    stratum: str,
    location: str | None = None,
) -> dict:
    sel = np.ones(len(pairs), dtype=bool) if stratum == "all" else scene.classes == stratum
    sel &= ~scene.truth_ongoing
    t, p = scene.truth_onset * sel, pred_onset * sel
    true_first = int(t[t > 0].min()) if (t > 0).any() else 0
    pred_first = int(p[p > 0].min()) if (p > 0).any() else 0
    now = np.stack([scene.roi.s, scene.roi.d], axis=-1)
    true_loc = pred_loc = None
    if true_first:
        q = int(np.flatnonzero(t == true_first)[0])
        true_loc = _location(now, tuple(pairs[q]), scene.true, true_first)
    if pred_first:
        q = int(np.flatnonzero(p == pred_first)[0])
        pred_loc = location or _location(now, tuple(pairs[q]), pred_future, pred_first)
    return {
        "warner": warner,
        "sample_id": sid,
        "stratum": stratum,
        "warn": pred_first > 0,
        "true_onset": true_first > 0,
        "pred_frame": pred_first or np.nan,
        "true_frame": true_first or np.nan,
        "pred_location": pred_loc,
        "true_location": true_loc,
    }


def _ttc_onsets(scene: SampleScene, pairs: np.ndarray, threshold: float, cfg: WarningConfig):
    """The TTC warner's decision as an onset of its pair (frame 1: 'now', matched at any frame)."""
    w = ttc_warning(scene.roi, threshold, cfg.v_lat_threshold)
    onset = np.zeros(len(pairs), dtype=int)
    if w.warn:
        other = int(np.flatnonzero(scene.roi.ids == w.pair[1])[0])
        q = np.flatnonzero((pairs[:, 0] == 0) & (pairs[:, 1] == other))
        onset[q] = 1
    return onset, w.location


def build_scenes(extracted_dir: Path, test, cfg: WarningConfig) -> dict[int, SampleScene]:
    states = _states_at_t0(Path(extracted_dir), test.sample_id)
    t_obs = test.obs[0].shape[1]
    n_past = min(cfg.lookback_frames, t_obs - 1)
    scenes = {}
    for i, sid in enumerate(map(int, test.sample_id)):
        ids, st = states[sid]
        origin = test.origin[i].astype(float)
        roi = RoiState(
            ids,
            origin[:, 0],
            origin[:, 1],
            st["v_s"],
            st["v_d"],
            st["psi_rel"],
            st["length"],
            st["width"],
            lane=st["lane"].astype(int),
        )
        past = (test.obs[i][:, t_obs - 1 - n_past : t_obs - 1] + origin[:, None]).astype(float)
        true = (test.fut[i] + origin[:, None]).astype(float)
        scene = SampleScene(roi, past, true, np.array([]), np.array([]), np.array([]))
        c = _onsets(scene, true, cfg)
        scene.classes = pair_classes(roi.s, c.pairs)
        scene.truth_onset, scene.truth_ongoing = c.onset, c.ongoing
        scenes[sid] = scene
    return scenes


def evaluate_warnings(
    predictors: dict[str, tuple[object, str]],
    extracted_dir: Path,
    adjacency_file: Path,
    cfg: WarningConfig,
    *,
    match_tolerance_frames: int = 10,
    pr_thw_buffers=(0.0, 0.3, 0.6),
    pr_ttc_thresholds=(1.0, 2.0, 3.0, 4.0, 5.0),
    batch_size: int = 32,
):
    """``predictors``: name -> (model or None for constant velocity, kernel for its adjacency).

    Returns ``(pairs, egos, summary, curves)``: the pair-level and ego-level rows, the table
    (warner x level x stratum) and the precision-recall points.
    """
    horizon = cfg.horizon
    pair_rows, ego_rows, curve_rows = [], [], []
    scenes = None
    for name, (model, kernel) in predictors.items():
        test = load_samples(extracted_dir, adjacency_file, kernel, horizon, splits=("test",))["test"]
        if scenes is None:
            scenes = build_scenes(extracted_dir, test, cfg)
        preds = _predictions(model, test, horizon, batch_size)
        order = {int(s): i for i, s in enumerate(test.sample_id)}
        for thw in sorted(set(pr_thw_buffers) | {cfg.thw_buffer_s}):
            c_thw = dataclasses.replace(cfg, thw_buffer_s=float(thw))
            main = thw == cfg.thw_buffer_s  # the configured warner: all tables
            egos_all = []
            for sid, scene in scenes.items():
                future = preds[sid] + test.origin[order[sid]][:, None]
                c = _onsets(scene, future, c_thw)
                rows = [
                    _ego_row(name, sid, scene, c.onset, c.pairs, future, st)
                    for st in (("all", *RISK_STRATA) if main else ("all",))
                ]
                egos_all.append(rows[0])
                if main:
                    pair_rows.append(_pair_rows(name, sid, scene, c.onset, match_tolerance_frames))
                    ego_rows += rows
            curve_rows.append(_curve_point(name, "thw_buffer_s", thw, egos_all))
    for threshold in sorted(set(pr_ttc_thresholds) | {cfg.ttc_threshold_s}):
        main = threshold == cfg.ttc_threshold_s
        egos_all = []
        for sid, scene in scenes.items():
            pairs = np.stack(np.triu_indices(len(scene.roi.ids), 1), axis=1)
            onset, loc = _ttc_onsets(scene, pairs, threshold, cfg)
            rows = [
                _ego_row("ttc", sid, scene, onset, pairs, None, st, loc)
                for st in (("all", *RISK_STRATA) if main else ("all",))
            ]
            egos_all.append(rows[0])
            if main:
                pair_rows.append(_pair_rows("ttc", sid, scene, onset, 0, any_frame=True))
                ego_rows += rows
        curve_rows.append(_curve_point("ttc", "ttc_threshold_s", threshold, egos_all))
    pairs = pd.concat(pair_rows, ignore_index=True)
    egos = pd.DataFrame(ego_rows)
    return pairs, egos, summarize_warnings(pairs, egos), pd.DataFrame(curve_rows)


def _curve_point(warner: str, parameter: str, value: float, egos: list[dict]) -> dict:
    """Ego-level precision, recall and F1 of one warner setting (a precision-recall point)."""
    g = pd.DataFrame(egos)
    warn, true = g["warn"].to_numpy(bool), g["true_onset"].to_numpy(bool)
    c = _counts(
        int((warn & true).sum()),
        int((warn & ~true).sum()),
        int((~warn & true).sum()),
        int((~warn & ~true).sum()),
    )
    return {
        "warner": warner,
        "parameter": parameter,
        "value": float(value),
        "precision": c["precision"],
        "recall": c["recall"],
        "f1": c["f1"],
    }


def summarize_warnings(pairs: pd.DataFrame, egos: pd.DataFrame) -> pd.DataFrame:
    """Confusion counts, precision, recall, F1, prevalence, lead time and timing error per
    warner, level and stratum."""
    out = []
    for (name, stratum), g in pairs.groupby(["warner", "stratum"], sort=False):
        out.append(_pair_summary(name, stratum, g))
    for name, g in pairs.groupby("warner", sort=False):
        out.append(_pair_summary(name, "all", g))
    for (name, stratum), g in egos.groupby(["warner", "stratum"], sort=False):
        warn, true = g["warn"].to_numpy(bool), g["true_onset"].to_numpy(bool)
        hits = g[warn & true]
        out.append(
            {
                "warner": name,
                "level": "ego",
                "stratum": stratum,
                "n": len(g),
                **_counts(
                    int((warn & true).sum()),
                    int((warn & ~true).sum()),
                    int((~warn & true).sum()),
                    int((~warn & ~true).sum()),
                ),
                "lead_time_s_mean": float(hits["true_frame"].mean() * DT) if len(hits) else np.nan,
                "timing_error_s_mean": float((hits["pred_frame"] - hits["true_frame"]).mean() * DT)
                if len(hits) and name != "ttc"
                else np.nan,
                "location_match": float((hits["pred_location"] == hits["true_location"]).mean())
                if len(hits)
                else np.nan,
            }
        )
    order = {s: k for k, s in enumerate(("all", *RISK_STRATA))}
    table = pd.DataFrame(out)
    return table.sort_values(
        ["level", "warner", "stratum"],
        key=lambda c: c.map(order) if c.name == "stratum" else c,
        kind="stable",
        ignore_index=True,
    )


def _pair_summary(name: str, stratum: str, g: pd.DataFrame) -> dict:
    pred, true, matched = g["pred_frame"] > 0, g["true_frame"] > 0, g["matched"]
    hits = g[matched]
    return {
        "warner": name,
        "level": "pair",
        "stratum": stratum,
        "n": len(g),
        **_counts(
            int(matched.sum()),
            int((pred & ~matched).sum()),
            int((true & ~matched).sum()),
            int((~pred & ~true).sum()),
            positives=int(true.sum()),
            n=len(g),
        ),
        "lead_time_s_mean": float(hits["true_frame"].mean() * DT) if len(hits) else np.nan,
        "timing_error_s_mean": float((hits["pred_frame"] - hits["true_frame"]).mean() * DT)
        if len(hits) and name != "ttc"
        else np.nan,
        "location_match": np.nan,
    }


def _counts(tp: int, fp: int, fn: int, tn: int, positives: int | None = None, n: int | None = None) -> dict:
    n = tp + fp + fn + tn if n is None else n
    positives = tp + fn if positives is None else positives
    return {
        "positives": positives,
        "prevalence": positives / n if n else np.nan,
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
        "precision": tp / (tp + fp) if tp + fp else np.nan,
        "recall": tp / (tp + fn) if tp + fn else np.nan,
        "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else np.nan,
    }


def pr_figure(curves: pd.DataFrame):
    """Precision against recall (ego level) of each warner over its parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for name, g in curves.groupby("warner", sort=False):
        g = g.sort_values("value")
        ax.plot(g["recall"], g["precision"], marker="o", label=f"{name} ({g['parameter'].iloc[0]})")
        for r in g.itertuples():
            ax.annotate(
                f"{r.value:g}", (r.recall, r.precision), fontsize=7, textcoords="offset points", xytext=(3, 3)
            )
    ax.set_xlabel("recall (ego level)")
    ax.set_ylabel("precision (ego level)")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.set_title("Warnings on the test split: conflict onsets within the horizon", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
