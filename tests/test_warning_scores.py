"""The offline warning scores on hand-made rows: trivial warners cannot win the headline, the
threshold-free scores rank, lead times against the reaction times, intervals by LC event."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lcew.risk.warning_scores import (
    _counts,
    episode_table,
    event_bootstrap,
    lead_times,
    pair_severity,
    plain_table,
    ranking_scores,
    recall_at_false_alarm_rates,
    threshold_free,
)


def _egos(warner: str, true, warn, score, events) -> pd.DataFrame:
    n = len(true)
    return pd.DataFrame(
        {
            "warner": warner,
            "sample_id": np.arange(n),
            "event_id": events,
            "stratum": "all",
            "score": score,
            "warn": warn,
            "true_onset": true,
        }
    )


def test_always_and_never_warning_have_no_correlation_whatever_their_f1():
    # 175 of 228 positive (the default data's ego prevalence): always warning has the best F1
    always, never = _counts(175, 53, 0, 0), _counts(0, 0, 175, 53)
    model = _counts(101, 10, 74, 43)
    assert always["f1"] > model["f1"]
    assert always["mcc"] == 0 and never["mcc"] == 0 and model["mcc"] > 0.2
    assert always["balanced_accuracy"] == 0.5 and model["balanced_accuracy"] > 0.5


def test_a_constant_score_ranks_nothing_and_a_perfect_one_everything():
    true = np.array([1, 1, 1, 0, 0, 1, 0, 1], dtype=bool)
    constant = threshold_free(true, np.ones(len(true)))
    assert constant["roc_auc"] == 0.5 and constant["pr_auc"] == pytest.approx(true.mean())
    perfect = threshold_free(true, true.astype(float) + 0.1 * np.arange(len(true)))
    assert perfect["roc_auc"] == 1.0 and perfect["pr_auc"] == 1.0
    assert np.isnan(threshold_free(np.ones(3, dtype=bool), np.arange(3.0))["roc_auc"])


@pytest.mark.parametrize("decimals", [0, 1, 3])
def test_ranking_scores_are_scikit_learns_under_bootstrap_weights_and_ties(decimals):
    # the oracle: scikit-learn per resample; rounded scores tie (decimals 0: a handful of
    # values), multinomial weights leave samples out (weight 0) and tie groups empty
    from sklearn.metrics import average_precision_score, roc_auc_score

    rng = np.random.default_rng(decimals)
    n = 60
    true = rng.random(n) < 0.3
    score = np.round(rng.normal(size=n) + true, decimals)
    weights = rng.multinomial(n, np.full(n, 1 / n), size=40).astype(float)
    weights[0] = true  # a resample of positives only: no AUC
    got = ranking_scores(true, score, weights)
    assert np.isnan(got[0]).all()
    for w, (roc, pr) in zip(weights[1:], got[1:]):
        assert roc == pytest.approx(roc_auc_score(true, score, sample_weight=w), rel=1e-12, abs=1e-12)
        assert pr == pytest.approx(
            average_precision_score(true, score, sample_weight=w), rel=1e-12, abs=1e-12
        )
    plain = ranking_scores(true, score)[0]
    assert plain[0] == pytest.approx(roc_auc_score(true, score), rel=1e-12)
    assert plain[1] == pytest.approx(average_precision_score(true, score), rel=1e-12)


def test_lead_time_shares_against_the_reaction_times():
    lead = np.array([0.2, 0.8, 1.3, 1.5, 1.7, 2.0])
    out = lead_times(lead)
    assert out["lead_share_ge_1_3s"] == pytest.approx(4 / 6) and out["lead_share_ge_1_7s"] == pytest.approx(
        2 / 6
    )
    assert out["lead_time_s_median"] == pytest.approx(1.4)
    assert np.isnan(lead_times(np.array([]))["lead_time_s_median"])


def test_intervals_resample_events_not_samples():
    """Ten copies of each of 40 events hold no more information than the 40 events: the event
    bootstrap gives them about the same interval (a sample bootstrap would narrow it ~3x)."""
    rng = np.random.default_rng(1)
    true = rng.random(40) < 0.6
    warn = np.where(rng.random(40) < 0.75, true, ~true)
    one = _egos("m", true, warn, warn.astype(float), np.arange(40))
    ten = _egos(
        "m",
        np.repeat(true, 10),
        np.repeat(warn, 10),
        np.repeat(warn, 10).astype(float),
        np.repeat(np.arange(40), 10),
    )
    (a, _), (b, _) = event_bootstrap(one, "m", 800, 0), event_bootstrap(ten, "m", 800, 0)
    width = lambda t: float(t["mcc_hi"].iloc[0] - t["mcc_lo"].iloc[0])  # noqa: E731
    assert width(a) > 0.1 and 0.7 < width(b) / width(a) < 1.4


def test_paired_comparisons_tell_a_better_warner_from_the_reference():
    rng = np.random.default_rng(2)
    events = np.repeat(np.arange(60), 3)
    true = rng.random(len(events)) < 0.6
    good = np.where(rng.random(len(events)) < 0.95, true, ~true)
    coin = rng.random(len(events)) < 0.6
    egos = pd.concat(
        [
            _egos("ref", true, coin, coin.astype(float), events),
            _egos("good", true, good, good.astype(float), events),
            _egos("same", true, coin, coin.astype(float), events),
        ]
    )
    intervals, comparisons = event_bootstrap(egos, "ref", 500, 0)
    mcc = comparisons[comparisons["measure"] == "mcc"].set_index("warner")
    assert mcc.loc["good", "lo"] > 0 and mcc.loc["good", "reference_better_share"] < 0.01
    assert mcc.loc["same", "difference_mean"] == 0 and mcc.loc["same", "lo"] == 0 == mcc.loc["same", "hi"]
    assert set(intervals["warner"]) == {"ref", "good", "same"} and (comparisons["events"] == 60).all()


def test_recall_at_a_fixed_false_alarm_rate():
    # 5 negatives: one warned at the top score is a 20 % false-alarm rate
    true = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0], dtype=bool)
    score = np.array([0.9, 0.8, 0.3, 0.2, 0.95, 0.1, 0.1, 0.1, 0.1])
    out = recall_at_false_alarm_rates(true, score)
    assert out["recall_at_far_0_1"] == 0.0  # the top score is a false alarm
    assert out["recall_at_far_0_2"] == 1.0  # above 0.1 after it: every positive


def test_episodes_are_runs_of_consecutive_anchors():
    # one LC event, anchors every 10 frames with a gap between 20 and 40
    egos = _egos("m", [0, 1, 0, 0, 1], [1, 1, 0, 1, 0], 0.0, 7).assign(t0=[0, 10, 20, 40, 50])
    row = episode_table(egos.astype({"warn": bool, "true_onset": bool}), spacing=10).iloc[0]
    assert row["warning_episodes_per_lc"] == 2  # anchors 0-10, and 40
    assert row["conflict_episodes_per_lc"] == 2  # 10, and 50
    assert row["false_alarm_episodes_per_lc"] == 1  # 40 warns with no conflict in its run
    assert row["missed_conflict_episodes_per_lc"] == 1  # 50 is not warned
    assert row["false_alarms_per_lc"] == 2  # anchors 0 and 40
    assert row["false_alarms_per_hour"] == pytest.approx(2 / (5 * 10 * 0.1 / 3600))


def test_plain_driving_scores_silence_per_hour_and_per_segment():
    # two plain segments (pseudo-events -1, -2) of 4 anchors every 10 frames; one true conflict
    t0 = [0, 10, 20, 30] * 2
    true = [0, 0, 0, 0, 0, 0, 1, 0]
    rows = [
        _egos("quiet", true, [0, 0, 0, 0, 0, 0, 1, 0], 0.0, [-1] * 4 + [-2] * 4),
        _egos("flicker", true, [1, 0, 1, 0, 0, 0, 0, 0], 0.0, [-1] * 4 + [-2] * 4),
        _egos("always", true, [1] * 8, 1.0, [-1] * 4 + [-2] * 4),
    ]
    plain = pd.concat(rows, ignore_index=True).assign(t0=t0 * 3).astype({"warn": bool, "true_onset": bool})
    table = plain_table(plain, spacing=10).set_index("warner")
    hours = 8 * 10 * 0.1 / 3600
    assert (table["plain_segments"] == 2).all() and table["plain_hours"].eq(hours).all()
    assert table.loc["quiet", "plain_false_alarms_per_hour"] == 0  # its one warning is a hit
    assert table.loc["flicker", "plain_false_alarm_episodes_per_hour"] == pytest.approx(2 / hours)
    assert table.loc["flicker", "plain_false_alarm_episodes_per_segment"] == 1
    # always warning: 7 false anchors; its run in segment -2 holds the conflict, so one episode
    assert table.loc["always", "plain_false_alarms_per_hour"] == pytest.approx(7 / hours)
    assert table.loc["always", "plain_false_alarm_episodes_per_hour"] == pytest.approx(1 / hours)
    assert table.loc["always", "plain_warned_share"] == 1 and table["plain_conflict_share"].eq(1 / 8).all()
    # the ego's own conflicts: none here, so the quiet warner's one warning is a false alarm there
    direct = rows[0].assign(stratum="direct", true_onset=0, t0=t0)
    table = plain_table(pd.concat([plain, direct]).astype({"warn": bool, "true_onset": bool}), 10)
    table = table.set_index("warner")
    assert table.loc["quiet", "plain_direct_conflict_share"] == 0
    assert table.loc["quiet", "plain_direct_false_alarms_per_hour"] == pytest.approx(1 / hours)
    assert table.loc["quiet", "plain_false_alarms_per_hour"] == 0 and pd.isna(
        table.loc["flicker", "plain_direct_warned_share"]
    )


def test_severity_of_a_closing_pair_from_its_true_future():
    """A follower 5 m (bumper to bumper) behind its leader over a 1 s future: closing at 4 m/s
    its TTC falls below 1 s and its DRAC above 3 m/s^2 (severe); closing at 1 m/s from 20 m,
    the pair stays far from both."""
    frames = np.arange(1, 11) * 0.1
    length = np.array([4.0, 4.0])

    def pair(gap, closing):
        leader = 4.0 + gap + 10.0 * frames
        follower = (10.0 + closing) * frames
        return np.stack([np.stack([follower, 0 * frames], -1), np.stack([leader, 0 * frames], -1)])

    width = np.array([1.8, 1.8])
    min_ttc, max_drac = pair_severity(pair(5.0, 4.0), length, width, 0, 1)
    assert 0 < min_ttc < 1.0 and max_drac > 3.0
    min_ttc, max_drac = pair_severity(pair(20.0, 1.0), length, width, 0, 1)
    assert min_ttc > 10 and max_drac < 0.1
    # the same closing pair a lane apart (3.5 m) is in nobody's path: no TTC, no DRAC
    beside = pair(5.0, 4.0)
    beside[1, :, 1] = 3.5
    assert pair_severity(beside, length, width, 0, 1) == (np.inf, 0.0)


def test_pet_of_a_cut_in_from_its_true_future():
    """A car 10 m ahead of a follower moves into its lane (reaching its path at 0.5 s); its rear
    bumper then marks the conflict point (17 m), which the follower, 8 m/s faster and its front
    bumper 6 m short of it, reaches 0.33-0.4 s later: a severe PET. The same cut-in 40 m ahead:
    the follower does not reach the point within the 2 s horizon (inf); never in one path: inf."""
    from lcew.risk.warning_scores import pair_pet

    frames = np.arange(1, 21) * 0.1
    length, width = np.array([4.0, 4.0]), np.array([1.8, 1.8])

    def cut_in(ahead):
        follower = np.stack([18.0 * frames, 0 * frames], -1)
        d = np.clip(3.5 - 3.5 * frames, 0.0, None)  # in the follower's lane (|d| < 1.8) from 0.5 s on
        merger = np.stack([4.0 + ahead + 10.0 * frames, d], -1)
        return np.stack([follower, merger])

    pet = pair_pet(cut_in(10.0), length, width, 0, 1)
    assert 0.3 <= pet <= 0.45
    assert pair_pet(cut_in(40.0), length, width, 0, 1) == np.inf
    # ahead by 1 m only, the follower's front is already past the merger's rear: PET 0
    assert pair_pet(cut_in(1.0), length, width, 0, 1) == 0.0
    beside = cut_in(10.0)
    beside[1, :, 1] = 3.5
    assert pair_pet(beside, length, width, 0, 1) == np.inf


def test_a_conflict_is_graded_by_who_it_involves():
    """First true onset between the ego and another: direct; between its two nearest others:
    near_indirect; between two vehicles 60 and 70 m behind, with nearer ones between: far."""
    from lcew.risk.warning_scores import SampleScene, grade_truth
    from lcew.risk.warnings import RoiState

    s = np.array([0.0, 8.0, -7.0, -20.0, -35.0, -60.0, -70.0])
    n = len(s)
    roi = RoiState(np.arange(n), s, np.zeros(n), np.full(n, 5.0), np.zeros(n), np.zeros(n),
                   np.full(n, 4.5), np.full(n, 1.8), np.zeros(n, int))  # fmt: skip
    pairs = np.stack(np.triu_indices(n, 1), axis=1)
    true = np.repeat(np.stack([s, np.zeros(n)], -1)[:, None], 20, axis=1)

    def grade(a, b):
        onset = np.zeros(len(pairs), int)
        onset[int(np.flatnonzero((pairs[:, 0] == a) & (pairs[:, 1] == b))[0])] = 5
        scene = SampleScene(roi, np.zeros((n, 0, 2)), true, np.array([""] * len(pairs)), onset,
                            np.zeros(len(pairs), bool))  # fmt: skip
        return grade_truth(scene, pairs)

    assert grade(0, 1)[2] == "direct" and grade(1, 2)[2] == "near_indirect"
    assert grade(5, 6)[2] == "far_indirect" and grade(5, 6)[1] == ">=25 m"


def test_over_training_seeds_the_reference_is_compared_seed_by_seed_and_by_event():
    """Three seeds of a warner right on 80 % of 60 events' samples against constant velocity
    (one seed, right on 55 %) and a copy of the reference: better than CV with both intervals
    above 0; the copy cannot be told apart (difference 0)."""
    from lcew.risk.warning_scores import seed_table

    rng = np.random.default_rng(4)
    events = np.repeat(np.arange(60), 5)
    true = rng.random(len(events)) < 0.5
    rows = []
    for s in (0, 1, 2):
        right = rng.random(len(events)) < 0.8
        warn = np.where(right, true, ~true)
        for name in ("stgcnn_mi", "copy"):
            rows.append(_egos(name, true, warn, warn.astype(float), events).assign(seed=s))
    right = rng.random(len(events)) < 0.55
    rows.append(_egos("cv", true, np.where(right, true, ~true), right.astype(float), events).assign(seed=-1))
    per_seed, cmp = seed_table(pd.concat(rows, ignore_index=True), "stgcnn_mi", 300, 0)
    assert len(per_seed) == 7 and set(per_seed["seed"]) == {-1, 0, 1, 2}
    cmp = cmp.set_index("warner")
    assert cmp.loc["cv", "seeds"] == 3 and cmp.loc["cv", "verdict"] == "better"
    assert cmp.loc["cv", "mcc_seed_lo"] > 0 and cmp.loc["cv", "mcc_event_lo"] > 0
    assert cmp.loc["copy", "mcc_difference"] == 0 and cmp.loc["copy", "verdict"] == "cannot tell"
