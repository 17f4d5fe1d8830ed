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
* trivial warners in every table: ``always``, ``never`` and ``random`` (warning on a seeded
  random share of the samples equal to the warning rate of ``random_rate_of``); the headline
  measure is one they cannot win — the Matthews correlation (0 for always and never, ~0 for
  random; with most ego samples positive, always-warning has the highest F1, which stays a
  secondary column) — beside balanced accuracy and the threshold-free ROC and PR AUC of a
  score per warner: the urgency of its earliest predicted onset ((F + 1 - frame) / F, 0
  without one) for the predictors, 1 / min TTC for TTC.
* lead time of a hit (the true onset after t0): mean, median, quartiles and the shares of at
  least 1.3 s and 1.7 s (the paper's warned and unwarned reaction times).
* plain driving (the ``plain`` split: segments of one lane away from any lane change): per
  warner its warned share, false alarms and false-alarm episodes per hour there
  (:func:`plain_table`), always / never / random included — silence is scored, not assumed.
* intervals by LC event: samples of one event are not independent, so the bootstrap resamples
  events (percentile intervals of MCC and the AUCs), and warners are compared paired on the
  same resamples (``comparisons``: each warner minus the reference).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from scipy import stats

from lcew.data.roi import RISK_CLASSES as RISK_STRATA
from lcew.data.samples import PLAIN, sample_windows
from lcew.errors import ConfigError
from lcew.models.baselines import constant_velocity
from lcew.models.data import bucketed_batches, load_samples
from lcew.risk.obb import drac, ttc
from lcew.risk.warnings import DT, RoiState, WarningConfig, min_ttc, pair_classes, pair_conflicts, ttc_warning

#: the trivial warners of every table
BASELINES = ("always", "never", "random")
#: reaction times of the paper (s): the lead-time shares are of hits at least this early
REACTION_TIMES_S = (1.3, 1.7)

#: grades of a true conflict by its pair's true future where the two are in one path: severe
#: below this min TTC (s) or above this max DRAC (m/s^2, Table 3's upper threshold), moderate
#: below the second TTC, else mild (never in one path: mild)
SEVERE_TTC_S, SEVERE_DRAC_MPS2, MODERATE_TTC_S = 1.5, 3.0, 3.0
#: ... or below this post-encroachment time (s; PET < 1 s: a serious conflict, Allen et al.
#: 1978, and the closed loop's pet_levels_s), moderate below the second
SEVERE_PET_S, MODERATE_PET_S = 1.0, 2.0
SEVERITIES = ("severe", "moderate", "mild")
#: who a true conflict involves: the ego; two others among the ego's NEAR_VEHICLES nearest
#: ROI members at t0 (by |s|: the few vehicles a driver watches); others farther away
RELEVANCES = ("direct", "near_indirect", "far_indirect")
NEAR_VEHICLES = 3
#: the strata of the plain-driving rows: every ROI pair, and the ego's own (direct) pairs
PLAIN_STRATA = ("all", "direct")
#: distance bands (m, |s| from the ego at t0 of the nearer vehicle of the first true-onset pair)
DISTANCE_BANDS_M = (10.0, 25.0)

#: the ego-level columns a reader compares warners by (warnings.md and the report; the whole
#: table is warnings.csv)
EGO_SUMMARY_COLUMNS = (
    "warner",
    "n",
    "prevalence",
    "mcc",
    "mcc_lo",
    "mcc_hi",
    "balanced_accuracy",
    "roc_auc",
    "pr_auc",
    "recall_at_far_0_1",
    "precision",
    "recall",
    "f1",
    "lead_time_s_median",
    "lead_share_ge_1_3s",
    "lead_share_ge_1_7s",
    "warning_episodes_per_lc",
    "false_alarm_episodes_per_lc",
    "missed_conflict_episodes_per_lc",
    "false_alarms_per_hour",
    "plain_warned_share",
    "plain_false_alarm_episodes_per_hour",
    "location_match",
)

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
    event_id: int = -1  # the LC event the sample belongs to (the bootstrap's cluster)
    t0: int = -1  # its anchor frame (consecutive anchors of an event make episodes)
    severity: str = "none"  # of its most severe true conflict (SEVERITIES), none without one
    band: str = "none"  # distance band of its first true conflict
    relevance: str = "none"  # who its first true conflict involves (RELEVANCES)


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
    score: float | None = None,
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
    horizon = scene.true.shape[1]
    if score is None:  # the urgency of the earliest predicted onset
        score = (horizon + 1 - pred_first) / horizon if pred_first else 0.0
    return {
        "warner": warner,
        "sample_id": sid,
        "event_id": scene.event_id,
        "t0": scene.t0,
        "severity": scene.severity,
        "band": scene.band,
        "relevance": scene.relevance,
        "stratum": stratum,
        "score": float(score),
        "warn": pred_first > 0,
        "true_onset": true_first > 0,
        "pred_frame": pred_first or np.nan,
        "true_frame": true_first or np.nan,
        "pred_location": pred_loc,
        "true_location": true_loc,
    }


def _ttc_onsets(scene: SampleScene, pairs: np.ndarray, threshold: float, cfg: WarningConfig):
    """The TTC warner's decision as an onset of its pair (frame 1: 'now', matched at any frame),
    its location and its score (1 / min TTC)."""
    w = ttc_warning(scene.roi, threshold, cfg.v_lat_threshold)
    onset = np.zeros(len(pairs), dtype=int)
    if w.warn:
        other = int(np.flatnonzero(scene.roi.ids == w.pair[1])[0])
        q = np.flatnonzero((pairs[:, 0] == 0) & (pairs[:, 1] == other))
        onset[q] = 1
    t = min_ttc(scene.roi, cfg.v_lat_threshold)[0]
    return onset, w.location, (1.0 / t if np.isfinite(t) and t > 0 else 0.0)


def pair_severity(
    true: np.ndarray, length: np.ndarray, width: np.ndarray, a: int, b: int
) -> tuple[float, float]:
    """Min TTC and max DRAC of rows ``a``, ``b`` along their true future ``true (N, F, 2)``,
    at the frames where they overlap laterally (one is in the other's path: ``|d_a - d_b|``
    below half their widths' sum), the rear vehicle closing on the front one along s;
    overlapping boxes count as TTC 0. Never in each other's path within the horizon:
    ``(inf, 0)`` (a conflict of the lengthened boxes only)."""
    s_a, s_b = true[a, :, 0], true[b, :, 0]
    if len(s_a) < 2:
        return np.inf, 0.0
    v_a, v_b = np.gradient(s_a) / DT, np.gradient(s_b) / DT
    in_path = np.abs(true[a, :, 1] - true[b, :, 1]) < 0.5 * (width[a] + width[b])
    if not in_path.any():
        return np.inf, 0.0
    a_rear = s_a <= s_b
    gap = (np.abs(s_b - s_a) - 0.5 * (length[a] + length[b]))[in_path]
    v_rear, v_front = np.where(a_rear, v_a, v_b)[in_path], np.where(a_rear, v_b, v_a)[in_path]
    t = ttc(gap, v_rear, v_front)
    return float(np.min(np.where(np.isnan(t), 0.0, t))), float(np.max(drac(gap, v_rear, v_front)))


def pair_pet(true: np.ndarray, length: np.ndarray, width: np.ndarray, a: int, b: int) -> float:
    """Post-encroachment time of rows ``a``, ``b`` along their true future ``true (N, F, 2)``:
    at the first frame where one enters the other's path (``|d_a - d_b|`` below half their
    widths' sum) the front one's rear bumper marks the conflict point; the PET is the time until
    the rear one's front bumper reaches it (0 if it already has: the boxes overlap); inf when
    they never share a path, or the rear one does not reach the point within the horizon."""
    in_path = np.abs(true[a, :, 1] - true[b, :, 1]) < 0.5 * (width[a] + width[b])
    if not in_path.any():
        return np.inf
    k = int(np.argmax(in_path))
    front, rear = (a, b) if true[a, k, 0] > true[b, k, 0] else (b, a)
    point = true[front, k, 0] - 0.5 * length[front]
    reached = np.flatnonzero(true[rear, k:, 0] + 0.5 * length[rear] >= point)
    return float(reached[0] * DT) if len(reached) else np.inf


def grade_truth(scene: SampleScene, pairs: np.ndarray) -> tuple[str, str, str]:
    """The sample's severity (its most severe true-onset pair by min TTC, max DRAC and PET,
    :data:`SEVERITIES`), the distance band of its first true-onset pair and who that pair
    involves (:data:`RELEVANCES`); ``("none", "none", "none")`` without a true onset."""
    onset = np.where(scene.truth_ongoing, 0, scene.truth_onset)
    if not (onset > 0).any():
        return "none", "none", "none"
    worst = len(SEVERITIES) - 1
    roi = scene.roi
    for q in np.flatnonzero(onset > 0):
        min_ttc, max_drac = pair_severity(scene.true, roi.length, roi.width, *pairs[q])
        pet = pair_pet(scene.true, roi.length, roi.width, *pairs[q])
        severe = min_ttc < SEVERE_TTC_S or max_drac > SEVERE_DRAC_MPS2 or pet < SEVERE_PET_S
        moderate = min_ttc < MODERATE_TTC_S or pet < MODERATE_PET_S
        worst = min(worst, 0 if severe else 1 if moderate else 2)
    first = pairs[int(np.flatnonzero(onset == onset[onset > 0].min())[0])]
    near = min(abs(roi.s[k] - roi.s[0]) for k in first if k != 0)  # the other, or the nearer
    lo, hi = DISTANCE_BANDS_M
    band = f"<{lo:g} m" if near < lo else f"{lo:g}-{hi:g} m" if near < hi else f">={hi:g} m"
    if 0 in first:
        relevance = "direct"
    else:
        rank = np.argsort(np.argsort(np.abs(roi.s[1:] - roi.s[0]), kind="stable"), kind="stable") + 1
        nearest = {0, *(int(r) for r in np.flatnonzero(rank <= NEAR_VEHICLES) + 1)}
        relevance = "near_indirect" if set(int(k) for k in first) <= nearest else "far_indirect"
    return SEVERITIES[worst], band, relevance


def build_scenes(extracted_dir: Path, test, cfg: WarningConfig) -> dict[int, SampleScene]:
    if not len(test.sample_id):  # e.g. no plain-driving samples (samples.plain_per_test_event 0)
        return {}
    states = _states_at_t0(Path(extracted_dir), test.sample_id)
    samples = pd.read_parquet(
        Path(extracted_dir) / "samples.parquet", columns=["sample_id", "event_id", "t0"]
    )
    event_of = dict(zip(samples["sample_id"].astype(int), samples["event_id"].astype(int)))
    t0_of = dict(zip(samples["sample_id"].astype(int), samples["t0"].astype(int)))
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
        scene = SampleScene(
            roi, past, true, np.array([]), np.array([]), np.array([]), event_of[sid], t0_of[sid]
        )
        c = _onsets(scene, true, cfg)
        scene.classes = pair_classes(roi.s, c.pairs)
        scene.truth_onset, scene.truth_ongoing = c.onset, c.ongoing
        scene.severity, scene.band, scene.relevance = grade_truth(scene, c.pairs)
        scenes[sid] = scene
    return scenes


@dataclasses.dataclass(frozen=True, kw_only=True)
class WarningScoring:
    """How the offline evaluation scores the warners (conf/evaluate.yaml, ``warnings``)."""

    match_tolerance_frames: int  # a predicted onset matches a true one of the same pair within this
    pr_thw_buffers: tuple[float, ...]  # precision-recall points of the predictors
    pr_ttc_thresholds: tuple[float, ...]  # ... and of the TTC warner
    horizons: tuple[int, ...]  # scored besides warning.horizon, where models were trained
    bootstrap: int  # LC-event resamples of the intervals and comparisons
    seed: int  # of the resamples and of the random warner

    def __post_init__(self) -> None:
        if self.match_tolerance_frames < 0:
            raise ConfigError(
                "warnings.match_tolerance_frames", f"must be >= 0, got {self.match_tolerance_frames}"
            )
        if self.bootstrap < 1:
            raise ConfigError("warnings.bootstrap", f"must be >= 1, got {self.bootstrap}")


@dataclasses.dataclass
class WarningEvaluation:
    """The offline evaluation of every warner at one horizon."""

    pairs: pd.DataFrame  # pair-level rows
    egos: pd.DataFrame  # ego-level rows (warner, sample, stratum, score, warn, truth, frames)
    table: pd.DataFrame  # warner x level x stratum: counts, scores, lead times, intervals
    curves: pd.DataFrame  # precision-recall points over each warner's parameter
    comparisons: pd.DataFrame  # each warner minus the reference, paired by event resample
    episodes: pd.DataFrame  # per warner: warning / conflict episodes, false alarms per LC and hour
    #: per warner and training seed: MCC, ROC AUC, PR AUC (ego level, all strata)
    seeds: pd.DataFrame = dataclasses.field(default_factory=pd.DataFrame)
    #: the reference minus each warner over the training seeds, clustered by event
    seed_comparisons: pd.DataFrame = dataclasses.field(default_factory=pd.DataFrame)
    #: ego rows (strata PLAIN_STRATA, configured warners) of the plain-driving samples
    plain_egos: pd.DataFrame = dataclasses.field(default_factory=pd.DataFrame)


def evaluate_warnings(
    predictors: dict[str, tuple[object, str]],
    extracted_dir: Path,
    adjacency_file: Path,
    cfg: WarningConfig,
    scoring: WarningScoring,
    *,
    random_rate_of: str,
    batch_size: int,
    other_seeds: dict[str, list[tuple[int, object]]] | None = None,
    first_seeds: dict[str, int] | None = None,
) -> WarningEvaluation:
    """``predictors``: name -> (model or None for constant velocity, kernel for its adjacency).
    ``random_rate_of``: the predictor whose warning rate the random warner has (and the
    reference of the comparisons). ``other_seeds``: name -> (seed, model) of the same model
    trained at other seeds, scored at the configured warner only for the seed table;
    ``first_seeds``: the seed each of ``predictors`` was trained at."""
    match_tolerance_frames, seed = scoring.match_tolerance_frames, scoring.seed
    horizon = cfg.horizon
    pair_rows, ego_rows, curve_rows = [], [], []
    scenes = plain_scenes = None
    plain_rows = []
    for name, (model, kernel) in predictors.items():
        sets = load_samples(extracted_dir, adjacency_file, kernel, horizon, splits=("test", PLAIN))
        test, plain = sets["test"], sets[PLAIN]
        if scenes is None:
            scenes, plain_scenes = (
                build_scenes(extracted_dir, test, cfg),
                build_scenes(extracted_dir, plain, cfg),
            )
        plain_rows += _plain_rows(name, model, plain, plain_scenes, cfg, batch_size)
        preds = _predictions(model, test, horizon, batch_size)
        order = {int(s): i for i, s in enumerate(test.sample_id)}
        for thw in sorted(set(scoring.pr_thw_buffers) | {cfg.thw_buffer_s}):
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
    for threshold in sorted(set(scoring.pr_ttc_thresholds) | {cfg.ttc_threshold_s}):
        main = threshold == cfg.ttc_threshold_s
        egos_all = []
        for sid, scene in scenes.items():
            pairs = np.stack(np.triu_indices(len(scene.roi.ids), 1), axis=1)
            onset, loc, score = _ttc_onsets(scene, pairs, threshold, cfg)
            rows = [
                _ego_row("ttc", sid, scene, onset, pairs, None, st, loc, score)
                for st in (("all", *RISK_STRATA) if main else ("all",))
            ]
            egos_all.append(rows[0])
            if main:
                pair_rows.append(_pair_rows("ttc", sid, scene, onset, 0, any_frame=True))
                ego_rows += rows
        curve_rows.append(_curve_point("ttc", "ttc_threshold_s", threshold, egos_all))
    for sid, scene in plain_scenes.items():
        pairs = np.stack(np.triu_indices(len(scene.roi.ids), 1), axis=1)
        onset, loc, score = _ttc_onsets(scene, pairs, cfg.ttc_threshold_s, cfg)
        plain_rows += [_ego_row("ttc", sid, scene, onset, pairs, None, st, loc, score) for st in PLAIN_STRATA]
    seed_rows = [
        {**r, "seed": (first_seeds or {}).get(r["warner"], -1)}
        for r in ego_rows
        if r["stratum"] == "all" and r["warner"] in predictors
    ]
    for name, trained in (other_seeds or {}).items():
        kernel = predictors[name][1]
        test = load_samples(extracted_dir, adjacency_file, kernel, horizon, splits=("test",))["test"]
        order = {int(s): i for i, s in enumerate(test.sample_id)}
        for train_seed, model in trained:
            preds = _predictions(model, test, horizon, batch_size)
            for sid, scene in scenes.items():
                c = _onsets(scene, preds[sid] + test.origin[order[sid]][:, None], cfg)
                row = _ego_row(name, sid, scene, c.onset, c.pairs, None, "all")
                seed_rows.append({**row, "seed": train_seed})
    per_seed, seed_comparisons = seed_table(pd.DataFrame(seed_rows), random_rate_of, scoring.bootstrap, seed)
    egos = pd.DataFrame(ego_rows)
    rate = _warning_rate(egos, random_rate_of)
    ego_rows += _baseline_rows(scenes, rate, seed)
    # the plain-driving draws come after the LC ones: the LC rows stay what they were
    plain_rows += [r for r in _baseline_rows(plain_scenes, rate, seed + 1) if r["stratum"] in PLAIN_STRATA]
    pairs = pd.concat(pair_rows, ignore_index=True)
    egos = pd.DataFrame(ego_rows)
    table = summarize_warnings(pairs, egos)
    intervals, comparisons = event_bootstrap(egos, random_rate_of, scoring.bootstrap, seed)
    table = table.merge(intervals, on=["warner", "level", "stratum"], how="left")
    spacing = _anchor_spacing(egos)
    plain_egos = pd.DataFrame(plain_rows, columns=list(egos.columns))
    episodes = episode_table(egos, spacing).merge(plain_table(plain_egos, spacing), on="warner", how="left")
    table = table.merge(
        episodes.assign(level="ego", stratum="all"), on=["warner", "level", "stratum"], how="left"
    )
    return WarningEvaluation(
        pairs,
        egos,
        table,
        pd.DataFrame(curve_rows),
        comparisons,
        episodes,
        per_seed,
        seed_comparisons,
        plain_egos,
    )


def _plain_rows(
    name: str, model, plain, scenes: dict[int, "SampleScene"], cfg: WarningConfig, batch_size: int
):
    """Ego rows (:data:`PLAIN_STRATA`) of one predictor at the configured warner on the
    plain-driving samples."""
    if not len(plain.sample_id):
        return []
    preds = _predictions(model, plain, cfg.horizon, batch_size)
    order = {int(s): i for i, s in enumerate(plain.sample_id)}
    rows = []
    for sid, scene in scenes.items():
        future = preds[sid] + plain.origin[order[sid]][:, None]
        c = _onsets(scene, future, cfg)
        rows += [_ego_row(name, sid, scene, c.onset, c.pairs, future, st) for st in PLAIN_STRATA]
    return rows


def plain_table(plain: pd.DataFrame, spacing: int) -> pd.DataFrame:
    """Per warner, its behaviour in plain driving (segments of one lane away from any lane
    change, anchored every ``spacing`` frames as the LC events are): the share of anchors it
    warns at and the share with a true conflict; false alarms (warned anchors without a true
    onset) and false-alarm episodes (runs of warned anchors without one) per hour of plain
    driving; false-alarm episodes per segment. Where a warner should be silent, always-warning
    scores the most false alarms per hour and never-warning none. The same for the ego's own
    conflicts (``plain_direct_*``: pairs with the ego, a warning on one of them): in a queue most
    conflicts of the ROI are other vehicles' (``plain_conflict_share`` near the LC prevalence)."""
    columns = ["warner", "plain_segments", "plain_hours"]
    rows = {}
    for (name, stratum), w in plain.groupby(["warner", "stratum"], sort=False):
        if stratum not in PLAIN_STRATA:
            continue
        prefix = "plain_" if stratum == "all" else f"plain_{stratum}_"
        counts, segments, hours = _episode_counts(w, spacing)
        episodes, false_alarms = counts["false_alarm"], counts["false_alarms"]
        row = rows.setdefault(name, {"warner": name, "plain_segments": segments, "plain_hours": hours})
        measures = {
            "warned_share": float(w["warn"].mean()),
            "conflict_share": float(w["true_onset"].mean()),
            "false_alarms_per_hour": false_alarms / hours,
            "false_alarm_episodes_per_hour": episodes / hours,
            "false_alarm_episodes_per_segment": episodes / segments,
        }
        row.update({prefix + k: v for k, v in measures.items()})
        columns += [prefix + k for k in measures if prefix + k not in columns]
    return pd.DataFrame(list(rows.values()), columns=columns)


def seed_table(egos: pd.DataFrame, reference: str, n_boot: int, seed: int, level: float = 0.95):
    """Per warner and training seed the ego-level MCC, ROC AUC and PR AUC; and per warner the
    reference minus it, seed by seed (a warner trained once — constant velocity — pairs with
    every seed of the reference), averaged over the seeds: a t interval over the seeds (with 2
    or more) and a percentile interval from resampling LC events, the same resample for every
    seed (samples of one event share vehicles and moments). ``egos``: rows of stratum all with
    a ``seed`` column."""
    if egos.empty:
        return pd.DataFrame(), pd.DataFrame()
    events = np.sort(egos["event_id"].unique())
    rng = np.random.default_rng([seed, 27])
    counts = rng.multinomial(len(events), np.full(len(events), 1 / len(events)), size=n_boot)
    lo_q, hi_q = 100 * (1 - level) / 2, 100 * (1 + level) / 2
    point, boot, rows = {}, {}, []
    for (name, s), w in egos.groupby(["warner", "seed"], sort=False):
        w = w.sort_values("sample_id")
        true, warn = w["true_onset"].to_numpy(bool), w["warn"].to_numpy(bool)
        score = w["score"].to_numpy(float)
        c = _ego_counts(warn, true)
        point[name, s] = {"mcc": c["mcc"], **threshold_free(true, score)}
        weight = counts[:, np.searchsorted(events, w["event_id"].to_numpy())]
        tp, fp = weight @ (warn & true), weight @ (warn & ~true)
        fn, tn = weight @ (~warn & true), weight @ (~warn & ~true)
        den = np.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
        boot[name, s] = np.divide(tp * tn - fp * fn, den, out=np.zeros(n_boot), where=den > 0)
        rows.append({"warner": name, "seed": int(s), "n": len(w), **point[name, s]})
    per_seed = pd.DataFrame(rows)
    ref_seeds = sorted(s for n, s in point if n == reference)
    comparisons = []
    for name in per_seed["warner"].unique():
        if name == reference or not ref_seeds:
            continue
        mine = sorted(s for n, s in point if n == name)
        pairs = [(r, r if r in mine else mine[0]) for r in ref_seeds if r in mine or len(mine) == 1]
        if not pairs:
            continue
        row = {"reference": reference, "warner": name, "seeds": len(pairs)}
        for measure in ("mcc", "roc_auc", "pr_auc"):
            d = np.array([point[reference, a][measure] - point[name, b][measure] for a, b in pairs])
            mean, (lo, hi) = float(np.mean(d)), (np.nan, np.nan)
            if len(d) >= 2:
                half = stats.t.ppf(0.5 + level / 2, len(d) - 1) * np.std(d, ddof=1) / np.sqrt(len(d))
                lo, hi = mean - half, mean + half
            row[f"{measure}_difference"] = mean
            row[f"{measure}_seed_lo"], row[f"{measure}_seed_hi"] = lo, hi
        diff = np.mean([boot[reference, a] - boot[name, b] for a, b in pairs], axis=0)
        row["mcc_event_lo"], row["mcc_event_hi"] = np.percentile(diff, [lo_q, hi_q])
        decided = row["mcc_event_lo"] > 0 or row["mcc_event_hi"] < 0
        row["verdict"] = ("better" if row["mcc_event_lo"] > 0 else "worse") if decided else "cannot tell"
        comparisons.append(row)
    return per_seed, pd.DataFrame(comparisons)


def _anchor_spacing(egos: pd.DataFrame) -> int:
    """Frames between consecutive anchors of an LC event (``samples.stride``)."""
    steps = egos.sort_values(["event_id", "t0"]).groupby("event_id")["t0"].diff().dropna()
    steps = steps[steps > 0]
    return int(steps.min()) if len(steps) else 1


def _runs(flags: np.ndarray, t0: np.ndarray, spacing: int) -> list[np.ndarray]:
    """Index arrays of the maximal runs of True over consecutive anchors (``t0`` sorted)."""
    runs, current = [], []
    for k in range(len(flags)):
        if flags[k] and current and t0[k] - t0[current[-1]] == spacing:
            current.append(k)
            continue
        if current:
            runs.append(np.array(current))
        current = [k] if flags[k] else []
    if current:
        runs.append(np.array(current))
    return runs


def episode_table(egos: pd.DataFrame, spacing: int) -> pd.DataFrame:
    """Episodes per LC event and warner (stratum all): a warning episode is a run of warned
    anchors in a row, a conflict episode a run of anchors with a true onset. False-alarm
    episodes hold no anchor with a true onset, missed conflict episodes no warned anchor;
    false alarms per hour count warned anchors without a true onset over the time the test
    anchors span (one anchor per ``spacing`` frames of LC driving). Plain driving outside LC
    processes: :func:`plain_table`."""
    rows = []
    for name, w in egos[egos["stratum"] == "all"].groupby("warner", sort=False):
        counts, n_events, hours = _episode_counts(w, spacing)
        rows.append(
            {
                "warner": name,
                "lc_events": n_events,
                "warning_episodes_per_lc": counts["warning"] / n_events,
                "conflict_episodes_per_lc": counts["conflict"] / n_events,
                "false_alarm_episodes_per_lc": counts["false_alarm"] / n_events,
                "missed_conflict_episodes_per_lc": counts["missed"] / n_events,
                "false_alarms_per_lc": counts["false_alarms"] / n_events,
                "false_alarms_per_hour": counts["false_alarms"] / hours if hours else np.nan,
            }
        )
    return pd.DataFrame(rows)


def _episode_counts(w: pd.DataFrame, spacing: int) -> tuple[dict[str, int], int, float]:
    """One warner's rows of one stratum: its warning, conflict, false-alarm and missed-conflict
    episodes and false alarms (warned anchors without a true onset), summed over the events
    (LC events or plain segments); the number of events and the hours the anchors span."""
    counts = dict.fromkeys(("warning", "conflict", "false_alarm", "missed", "false_alarms"), 0)
    for _, e in w.sort_values(["event_id", "t0"]).groupby("event_id"):
        warn, true, t0 = e["warn"].to_numpy(bool), e["true_onset"].to_numpy(bool), e["t0"].to_numpy()
        warned, conflicts = _runs(warn, t0, spacing), _runs(true, t0, spacing)
        counts["warning"] += len(warned)
        counts["conflict"] += len(conflicts)
        counts["false_alarm"] += sum(not true[r].any() for r in warned)
        counts["missed"] += sum(not warn[r].any() for r in conflicts)
        counts["false_alarms"] += int((warn & ~true).sum())
    return counts, w["event_id"].nunique(), len(w) * spacing * DT / 3600


def _warning_rate(egos: pd.DataFrame, of: str) -> float:
    """The share of LC samples that warner ``of`` warns at (the random warner's rate)."""
    mine = egos[(egos["warner"] == of) & (egos["stratum"] == "all")]
    if mine.empty:
        raise ValueError(f"random_rate_of={of!r} is not among the evaluated warners")
    return float(mine["warn"].mean())


def _baseline_rows(scenes: dict[int, SampleScene], rate: float, seed: int) -> list[dict]:
    """Ego rows of the trivial warners: always, never, and random at ``rate`` (a warning "now"
    on every candidate pair: what a warner that ignores the scene can do)."""
    rng = np.random.default_rng(seed)
    rows = []
    for sid, scene in scenes.items():
        pairs = np.stack(np.triu_indices(len(scene.roi.ids), 1), axis=1)
        u = float(rng.random())
        for name, warns, score in (
            ("always", True, 1.0),
            ("never", False, 0.0),
            ("random", u < rate, 1.0 - u),
        ):
            onset = np.full(len(pairs), int(warns))
            for st in ("all", *RISK_STRATA):
                row = _ego_row(name, sid, scene, onset, pairs, None, st, None, score)
                # the ego-level decision is the baseline's, also where no pair can be scored (an
                # ego alone in its ROI, or with only ongoing conflicts): "always" warned only
                # where a pair was, and so scored MCC 0.17 on merge-heavy data
                row["warn"] = bool(warns)
                rows.append(row)
    return rows


def _curve_point(warner: str, parameter: str, value: float, egos: list[dict]) -> dict:
    """Ego-level precision, recall and F1 of one warner setting (a precision-recall point)."""
    g = pd.DataFrame(egos)
    warn, true = g["warn"].to_numpy(bool), g["true_onset"].to_numpy(bool)
    c = _ego_counts(warn, true)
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
                **_ego_counts(warn, true),
                **threshold_free(true, g["score"].to_numpy(float)),
                **recall_at_false_alarm_rates(true, g["score"].to_numpy(float)),
                **lead_times(hits["true_frame"].to_numpy(float) * DT),
                "timing_error_s_mean": float((hits["pred_frame"] - hits["true_frame"]).mean() * DT)
                if len(hits) and name not in ("ttc", *BASELINES)
                else np.nan,
                "location_match": float((hits["pred_location"] == hits["true_location"]).mean())
                if len(hits) and name not in BASELINES
                else np.nan,
            }
        )
    out += _graded_rows(egos)
    graded = (
        [f"severity:{g}" for g in SEVERITIES]
        + [f"band:{b}" for b in _band_names()]
        + [f"relevance:{r}" for r in RELEVANCES]
    )
    order = {s: k for k, s in enumerate(("all", *RISK_STRATA, *graded))}
    table = pd.DataFrame(out)
    return table.sort_values(
        ["level", "warner", "stratum"],
        key=lambda c: c.map(order) if c.name == "stratum" else c,
        kind="stable",
        ignore_index=True,
    )


def _band_names() -> list[str]:
    lo, hi = DISTANCE_BANDS_M
    return [f"<{lo:g} m", f"{lo:g}-{hi:g} m", f">={hi:g} m"]


def _graded_rows(egos: pd.DataFrame) -> list[dict]:
    """Ego-level rows per severity grade, distance band and relevance of the truth: the positives of that
    grade against every negative sample (a warning carries no grade, so precision there is
    against all negatives); recall is the share of that grade's conflicts warned."""
    rows = []
    base = egos[egos["stratum"] == "all"]
    for column, values in (("severity", SEVERITIES), ("band", _band_names()), ("relevance", RELEVANCES)):
        for value in values:
            for name, g in base.groupby("warner", sort=False):
                g = g[(g[column] == value) | ~g["true_onset"].astype(bool)]
                warn, true = g["warn"].to_numpy(bool), g["true_onset"].to_numpy(bool)
                rows.append(
                    {
                        "warner": name,
                        "level": "ego",
                        "stratum": f"{column}:{value}",
                        "n": len(g),
                        **_ego_counts(warn, true),
                        **threshold_free(true, g["score"].to_numpy(float)),
                    }
                )
    return rows


def ranking_scores(true: np.ndarray, score: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """ROC AUC and PR AUC (average precision) of ``score`` against ``true`` under each row of
    ``weights (B, n)`` (None: one row of ones): ``(B, 2)``, NaN where a row weighs one class only.

    The values of scikit-learn's ``roc_auc_score`` and ``average_precision_score`` with
    ``sample_weight`` (the trapezoid under the ROC points at each distinct score; the sum of
    recall steps times precision), the oracle of the tests: one sort for all rows, where the
    event bootstrap called them per resample (12,000 calls; the stage took 121 s with them, 74 s
    with this)."""
    true = np.asarray(true, dtype=bool)
    score = np.asarray(score, dtype=float)
    w = np.ones((1, len(true))) if weights is None else np.atleast_2d(np.asarray(weights, dtype=float))
    out = np.full((w.shape[0], 2), np.nan)
    if not len(true):
        return out
    order = np.argsort(-score, kind="stable")
    s, t, w = score[order], true[order], w[:, order]
    ends = np.append(np.flatnonzero(s[1:] != s[:-1]), len(s) - 1)  # last row of each distinct score
    tp = np.cumsum(w * t, axis=1)[:, ends]
    fp = np.cumsum(w * ~t, axis=1)[:, ends]
    pos, neg = tp[:, -1], fp[:, -1]
    ok = (pos > 0) & (neg > 0)
    tp0, fp0 = np.pad(tp, ((0, 0), (1, 0))), np.pad(fp, ((0, 0), (1, 0)))
    area = (np.diff(fp0, axis=1) * (tp0[:, 1:] + tp0[:, :-1])).sum(axis=1) / 2
    called = tp + fp
    precision = np.divide(tp, called, out=np.zeros_like(tp), where=called > 0)
    ap = (np.diff(tp0, axis=1) * precision).sum(axis=1)
    out[ok, 0] = area[ok] / (pos[ok] * neg[ok])
    out[ok, 1] = ap[ok] / pos[ok]
    return out


def threshold_free(true: np.ndarray, score: np.ndarray, weight: np.ndarray | None = None) -> dict:
    """ROC AUC and PR AUC (average precision) of a score against the truth (NaN where the truth
    has one class only): a constant score has ROC AUC 0.5 and PR AUC = prevalence."""
    roc, pr = ranking_scores(true, score, None if weight is None else weight[None, :])[0]
    return {"roc_auc": float(roc), "pr_auc": float(pr)}


#: false-alarm rates (share of ego samples without a true onset that are warned) at which
#: the warners' recalls are compared
FALSE_ALARM_RATES = (0.1, 0.2)


def recall_at_false_alarm_rates(true: np.ndarray, score: np.ndarray) -> dict:
    """The best recall a threshold on the score reaches without exceeding each false-alarm
    rate (``recall_at_far_0_1``, ...): warners compared at the same false-alarm rate."""
    from sklearn.metrics import roc_curve

    out = {}
    for far in FALSE_ALARM_RATES:
        key = f"recall_at_far_{str(far).replace('.', '_')}"
        if true.all() or not true.any():
            out[key] = np.nan
            continue
        fpr, tpr, _ = roc_curve(true, score)
        out[key] = float(tpr[fpr <= far + 1e-12].max())
    return out


def lead_times(lead_s: np.ndarray) -> dict:
    """Mean, median and quartiles of the hits' lead times and the shares at least as early as
    each of the paper's reaction times (``lead_share_ge_1_3s``, ...)."""
    has = len(lead_s) > 0
    q25, q50, q75 = np.percentile(lead_s, [25, 50, 75]) if has else (np.nan,) * 3
    out = {
        "lead_time_s_mean": float(lead_s.mean()) if has else np.nan,
        "lead_time_s_median": float(q50),
        "lead_time_s_q25": float(q25),
        "lead_time_s_q75": float(q75),
    }
    for r in REACTION_TIMES_S:
        out[f"lead_share_ge_{str(r).replace('.', '_')}s"] = (
            float((lead_s >= r - 1e-9).mean()) if has else np.nan
        )
    return out


def event_bootstrap(
    egos: pd.DataFrame, reference: str, n_boot: int, seed: int, level: float = 0.95
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Percentile intervals of each warner's ego-level MCC, ROC AUC and PR AUC (stratum all),
    resampling LC events with replacement (their samples share vehicles and moments); and each
    warner minus ``reference`` on the same resamples (paired): mean difference, interval, and
    the share of resamples in which the reference is better."""
    g = egos[egos["stratum"] == "all"]
    events = np.sort(g["event_id"].unique())
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(len(events), np.full(len(events), 1 / len(events)), size=n_boot)  # (B, E)
    lo_q, hi_q = 100 * (1 - level) / 2, 100 * (1 + level) / 2
    boot, rows = {}, []
    for name, w in g.groupby("warner", sort=False):
        w = w.sort_values("sample_id")
        col = np.searchsorted(events, w["event_id"].to_numpy())
        weight = counts[:, col]  # (B, samples): each sample weighs as often as its event is drawn
        true, warn = w["true_onset"].to_numpy(bool), w["warn"].to_numpy(bool)
        score = w["score"].to_numpy(float)
        tp, fp = weight @ (warn & true), weight @ (warn & ~true)
        fn, tn = weight @ (~warn & true), weight @ (~warn & ~true)
        den = np.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
        mcc = np.divide(tp * tn - fp * fn, den, out=np.zeros(n_boot), where=den > 0)
        aucs = ranking_scores(true, score, weight)  # (B, 2)
        boot[name] = {"mcc": mcc, "roc_auc": aucs[:, 0], "pr_auc": aucs[:, 1]}
        row = {"warner": name, "level": "ego", "stratum": "all"}
        for measure, values in boot[name].items():
            row[f"{measure}_lo"], row[f"{measure}_hi"] = np.nanpercentile(values, [lo_q, hi_q])
        rows.append(row)
    comparisons = []
    for name in boot:
        if name == reference or reference not in boot:
            continue
        for measure in ("mcc", "roc_auc", "pr_auc"):
            d = boot[name][measure] - boot[reference][measure]
            comparisons.append(
                {
                    "warner": name,
                    "reference": reference,
                    "measure": measure,
                    "difference_mean": float(np.nanmean(d)),
                    "lo": float(np.nanpercentile(d, lo_q)),
                    "hi": float(np.nanpercentile(d, hi_q)),
                    "reference_better_share": float(np.nanmean(d < 0)),
                    "events": len(events),
                    "resamples": n_boot,
                }
            )
    return pd.DataFrame(rows), pd.DataFrame(comparisons)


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


def _ego_counts(warn: np.ndarray, true: np.ndarray) -> dict:
    """:func:`_counts` of ego-level decisions against the truth (boolean arrays)."""
    return _counts(
        int((warn & true).sum()),
        int((warn & ~true).sum()),
        int((~warn & true).sum()),
        int((~warn & ~true).sum()),
    )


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
        "mcc": matthews(tp, fp, fn, tn),
        "balanced_accuracy": 0.5 * (tp / (tp + fn) + tn / (tn + fp)) if tp + fn and tn + fp else np.nan,
    }


def matthews(tp: float, fp: float, fn: float, tn: float) -> float:
    """Matthews correlation of a confusion table; 0 where a margin is empty (a warner that
    always or never warns). F1 would not do as a headline: with most ego samples positive
    (prevalence 0.77 on the default data) always warning scores F1 0.87, above every model."""
    den = np.sqrt(float(tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
    return float((tp * tn - fp * fn) / den) if den else 0.0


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


def roc_figure(egos: pd.DataFrame):
    """ROC curves (ego level) of each warner's score, the trivial warners included."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.metrics import roc_curve

    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    g = egos[egos["stratum"] == "all"]
    for name, w in g.groupby("warner", sort=False):
        true = w["true_onset"].to_numpy(bool)
        if true.all() or not true.any():
            continue
        fpr, tpr, _ = roc_curve(true, w["score"].to_numpy(float))
        auc = threshold_free(true, w["score"].to_numpy(float))["roc_auc"]
        ax.plot(fpr, tpr, label=f"{name} (AUC {auc:.2f})", ls=":" if name in BASELINES else "-")
    ax.plot([0, 1], [0, 1], color="grey", lw=0.5)
    ax.set_xlabel("false-alarm rate (ego samples without a true onset that are warned)")
    ax.set_ylabel("recall (ego level)")
    ax.set_title("Warnings on the test split: ROC of each warner's score", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
