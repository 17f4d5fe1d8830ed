"""OBB detection, eq. 5, TTC/DRAC, the LCEW / TTC warners and the online Warner."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import shapely

from lcew.errors import DataError
from lcew.models.baselines import constant_velocity
from lcew.pipeline.defaults import default, warner_config
from lcew.risk.obb import drac, extend_forward, heading_from_path, obb_overlap, ttc
from lcew.risk.warner import Warner
from lcew.risk.warnings import (
    DT,
    RoiState,
    WarningConfig,
    lcew_warning,
    pair_conflicts,
    placebo_warning,
    ttc_warning,
)

#: the warning definition of conf/warning/ (LCEW's)
WARNING = default(WarningConfig)


def box(cx, cy, psi, length, width):
    u = np.array([np.cos(psi), np.sin(psi)])
    n = np.array([-u[1], u[0]])
    c = np.array([cx, cy])
    corners = [
        c + sl * length / 2 * u + sw * width / 2 * n for sl, sw in ((1, 1), (1, -1), (-1, -1), (-1, 1))
    ]
    return shapely.Polygon(corners)


def overlap(a, b):
    return bool(obb_overlap(np.array(a[:2]), a[2], a[3], a[4], np.array(b[:2]), b[2], b[3], b[4]))


@pytest.mark.parametrize(
    "a, b, expected",
    [
        ((0, 0, 0, 4, 2), (3, 0, 0, 4, 2), True),  # overlapping, aligned
        ((0, 0, 0, 4, 2), (5, 0, 0, 4, 2), False),  # separated along x
        ((0, 0, 0, 4, 2), (0, 2.5, 0, 4, 2), False),  # separated along y
        ((0, 0, 0, 4, 2), (4, 0, 0, 4, 2), True),  # touching end to end
        ((0, 0, 0, 4, 2), (3.2, 1.8, np.pi / 4, 4, 2), True),  # rotated, corner inside
        ((0, 0, 0, 4, 2), (3.6, 2.6, np.pi / 4, 4, 2), False),  # rotated, only the AABBs overlap
    ],
)
def test_obb_cases(a, b, expected):
    assert overlap(a, b) is expected
    assert box(*a).intersects(box(*b)) is expected  # the cases mean what they say


def test_obb_agrees_with_shapely_on_random_boxes():
    rng = np.random.default_rng(0)
    n = 20_000
    ca, cb = rng.uniform(-3, 3, (n, 2)), rng.uniform(-3, 3, (n, 2))
    pa, pb = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    la, lb = rng.uniform(1, 6, n), rng.uniform(1, 6, n)
    wa, wb = rng.uniform(0.5, 3, n), rng.uniform(0.5, 3, n)
    ours = obb_overlap(ca, pa, la, wa, cb, pb, lb, wb)
    ref = np.array(
        [box(*ca[k], pa[k], la[k], wa[k]).intersects(box(*cb[k], pb[k], lb[k], wb[k])) for k in range(n)]
    )
    assert 0.2 < ref.mean() < 0.8  # both outcomes well represented
    np.testing.assert_array_equal(ours, ref)


def test_rear_box_extension_of_eq5():
    c, length = extend_forward(np.array([10.0, 0.0]), 0.0, 4.5, 5.0, 0.6)
    assert length == pytest.approx(4.5 + 3.0)
    np.testing.assert_allclose(c, [11.5, 0.0])  # grows forward only
    assert box(*c, 0.0, length, 1.8).bounds[0] == pytest.approx(10.0 - 2.25)
    c, _ = extend_forward(np.array([0.0, 0.0]), np.pi / 2, 4.0, 10.0, 0.6)
    np.testing.assert_allclose(c, [0.0, 3.0], atol=1e-12)


def test_pair_test_broad_phase_keeps_every_dense_verdict():
    """The distance pre-filter skips pairs, never a collision: same verdicts as testing every
    (pair, frame) with the separating-axis test, rear box lengthened (eq. 5)."""
    from lcew.risk.compiled import obb_pair_hits

    rng = np.random.default_rng(7)
    n, f = 40, 20
    start = np.stack([rng.uniform(0, 150, n), rng.integers(0, 3, n) * 3.5], axis=1)
    v = np.stack([rng.uniform(0, 8, n), rng.normal(0, 0.4, n)], axis=1)
    paths = start[:, None] + v[:, None] * DT * np.arange(f + 1)[None, :, None]
    length, width = rng.uniform(4, 12, n), rng.uniform(1.7, 2.6, n)
    psi = heading_from_path(paths, np.zeros(n))
    speed = np.linalg.norm(np.diff(paths, axis=1), axis=-1) / DT
    i, j = np.triu_indices(n, 1)
    hit = obb_pair_hits(
        np.ascontiguousarray(paths[:, 1:]), psi, speed, length, width, np.full(len(i), 0.6), i, j
    )
    dense = np.zeros_like(hit)
    for p, (a, b) in enumerate(zip(i, j)):
        for k in range(f):
            r, q = (a, b) if paths[a, k + 1, 0] <= paths[b, k + 1, 0] else (b, a)
            c, lo = extend_forward(paths[r, k + 1], psi[r, k], length[r], speed[r, k], 0.6)
            dense[p, k] = overlap(
                (*c, psi[r, k], lo, width[r]), (*paths[q, k + 1], psi[q, k], length[q], width[q])
            )
    assert dense.sum() > 10 and (~dense).sum() > 1000  # both verdicts occur
    np.testing.assert_array_equal(hit, dense)


def test_heading_from_path_keeps_heading_at_standstill_and_ignores_noise():
    path = np.array([[0, 0], [1, 1], [1, 1], [1, 2]], dtype=float)
    np.testing.assert_allclose(heading_from_path(path, 0.3, chord=1), [np.pi / 4, np.pi / 4, np.pi / 2])
    still = np.zeros((3, 2))
    np.testing.assert_allclose(heading_from_path(still, 0.3), [0.3, 0.3])
    # creeping at 0.3 m/s with 0.1 m position noise: the heading stays the observed one
    rng = np.random.default_rng(0)
    creep = np.column_stack([0.03 * np.arange(21), np.zeros(21)]) + rng.normal(0, 0.1, (21, 2))
    assert np.abs(heading_from_path(creep, 0.0)).max() < 0.35


def test_ttc_and_drac_by_hand():
    assert ttc(10.0, 12.0, 10.0) == pytest.approx(5.0)
    assert ttc(10.0, 10.0, 12.0) == np.inf and np.isnan(ttc(-1.0, 12.0, 10.0))
    assert drac(10.0, 12.0, 10.0) == pytest.approx(4.0 / 20.0)
    assert drac(10.0, 10.0, 12.0) == 0.0


def _roi(rows):
    df = pd.DataFrame(rows, columns=["track_id", "s", "d", "v_s", "v_d", "lane"])
    return RoiState(
        df["track_id"].to_numpy(),
        df["s"].to_numpy(float),
        df["d"].to_numpy(float),
        df["v_s"].to_numpy(float),
        df["v_d"].to_numpy(float),
        np.zeros(len(df)),
        np.full(len(df), 4.5),
        np.full(len(df), 1.8),
        df["lane"].to_numpy(),
    )


def _cv_future(roi, horizon):
    k = np.arange(1, horizon + 1)[None, :]
    return np.stack(
        [roi.s[:, None] + roi.v_s[:, None] * 0.1 * k, roi.d[:, None] + roi.v_d[:, None] * 0.1 * k], axis=-1
    )


def _first_hit_by_shapely(roi, future, thw=0.6):
    """Independent oracle: shapely boxes, rear one (ego here) lengthened forward."""
    for f in range(future.shape[1]):
        ego_len = 4.5 + roi.v_s[0] * thw
        e = box(future[0, f, 0] + 0.5 * roi.v_s[0] * thw, future[0, f, 1], 0.0, ego_len, 1.8)
        psi_b = np.arctan2(roi.v_d[1], roi.v_s[1])
        if e.intersects(box(future[1, f, 0], future[1, f, 1], psi_b, 4.5, 1.8)):
            return f + 1
    return None


def test_staged_cut_in_gives_a_front_warning_at_the_expected_frame():
    # ego in lane 1 at 10 m/s; a slower car ahead in lane 0 cuts into lane 1
    roi = _roi([(1, 0.0, -5.25, 10.0, 0.0, 1), (2, 14.0, -1.75, 6.0, -1.2, 0)])
    future = _cv_future(roi, 40)
    w = lcew_warning(roi, future, WARNING)
    expected = _first_hit_by_shapely(roi, future)
    assert expected is not None and w.warn
    assert w.first_frame == expected and w.location == "front" and w.direct
    assert w.pair == (1, 2) and w.horizon == 40
    # the same cut-in far enough ahead is no warning within 2 s
    far = _roi([(1, 0.0, -5.25, 10.0, 0.0, 1), (2, 60.0, -1.75, 6.0, -1.2, 0)])
    assert not lcew_warning(far, _cv_future(far, 20), WARNING).warn


def test_indirect_collision_behind_the_ego_is_a_rear_warning():
    roi = _roi(
        [(1, 0.0, -1.75, 5.0, 0.0, 0), (2, -20.0, -5.25, 12.0, 0.0, 1), (3, -14.0, -5.25, 4.0, 0.0, 1)]
    )
    w = lcew_warning(roi, _cv_future(roi, 30), WARNING)
    assert w.warn and w.location == "rear" and not w.direct and w.pair == (2, 3)


def test_ttc_warner_front_and_rear():
    front = _roi([(1, 0.0, -1.75, 10.0, 0.0, 0), (2, 15.0, -1.75, 5.0, 0.0, 0)])  # TTC 2.1 s
    w = ttc_warning(front, 3.0, WARNING.v_lat_threshold)
    assert w.warn and w.location == "front" and w.pair == (1, 2)
    rear = _roi([(1, 0.0, -1.75, 5.0, -0.5, 0), (2, -15.0, -5.25, 10.0, 0.0, 1)])  # target lane
    w = ttc_warning(rear, 3.0, WARNING.v_lat_threshold)
    assert w.warn and w.location == "rear"
    calm = _roi([(1, 0.0, -1.75, 5.0, 0.0, 0), (2, 40.0, -1.75, 5.0, 0.0, 0)])
    assert not ttc_warning(calm, 3.0, WARNING.v_lat_threshold).warn


def _frame(rows):
    df = pd.DataFrame(rows, columns=["track_id", "s", "d", "v_s", "lane"])
    return df.assign(v_d=0.0, psi_rel=0.0, length=4.5, width=1.8)


def test_warner_sees_a_vehicle_that_appears_mid_stream():
    cfg = warner_config(obs_frames=5, horizon=10, kernel="mi", warning=default(WarningConfig, kind="ttc"))
    warner = Warner(cfg)
    for t in range(8):
        rows = [(1, 10.0 + t, -1.75, 10.0, 0)]
        if t >= 4:
            rows.append((7, 5.0 + t, -5.25, 10.0, 1))  # appears at the 5th frame
        warner.step(_frame(rows), egos=[1])
        assert (7 in warner.last_roi[1]) == (t >= 4)


def test_warner_runs_the_predictor_batched_and_warns():
    calls = []

    def cv(x, a, mask):
        calls.append(x.shape[0])
        return constant_velocity(x, 20) * mask[:, None, None, :]

    cfg = warner_config(obs_frames=10, horizon=20, kernel="mi")
    warner = Warner(cfg, predictor=cv)
    out = {}
    for t in range(12):
        # ego 1 closes in on slow car 2 in its lane; ego 3 cruises alone far behind
        out = warner.step(
            _frame(
                [
                    (1, 1.0 * t, -1.75, 10.0, 0),
                    (2, 18.0 + 0.2 * t, -1.75, 2.0, 0),
                    (3, -200.0 + 1.0 * t, -5.25, 10.0, 1),
                ]
            ),
            egos=[1, 3],
        )
    assert set(calls) == {2}  # one batch for both egos
    assert out[1].warn and out[1].location == "front" and out[1].pair == (1, 2)
    assert not out[3].warn


def test_the_cv_warner_of_the_config_is_the_lcew_rule_on_constant_velocity_predictions(compose, tmp_path):
    """warning=cv (Table 3's constant-velocity arm) as simulate builds it: the decisions of
    the lcew rule fed constant-velocity predictions, step by step; it warns the ego closing in
    on a slow car and not the one cruising alone."""
    from lcew.pipeline import stages
    from lcew.pipeline.online_warner import warner_from_config

    plain = stages.resolved(compose("simulate", ["warning=cv"]))
    built = warner_from_config(plain, obs_frames=10, store_dir=tmp_path)
    assert built.cfg.warning.kind == "cv" and built.cfg.kernel is None  # no adjacency built
    # by hand: with an L adjacency built every step, which constant velocity ignores
    horizon = built.cfg.warning.horizon
    by_hand = Warner(
        warner_config(obs_frames=10, horizon=horizon, kernel="l", warning=built.cfg.warning),
        predictor=lambda x, a, m: constant_velocity(x, horizon) * m[:, None, None, :],
    )
    warned = set()
    for t in range(14):
        rows = [
            (1, 1.0 * t, -1.75, 10.0, 0),
            (2, 18.0 + 0.2 * t, -1.75, 2.0, 0),
            (3, -200.0 + t, -5.25, 10.0, 1),
        ]
        a, b = built.step(_frame(rows), egos=[1, 3]), by_hand.step(_frame(rows), egos=[1, 3])
        assert a == b
        warned |= {e for e, d in a.items() if d.warn}
    assert warned == {1}


@pytest.mark.parametrize("col, value", [("s", np.nan), ("v_s", np.inf), ("length", 0.0), ("width", -1.0)])
def test_warner_rejects_bad_states(col, value):
    warner = Warner(
        warner_config(obs_frames=20, horizon=20, kernel="mi", warning=default(WarningConfig, kind="none"))
    )
    frame = _frame([(1, 0.0, -1.75, 10.0, 0), (2, 10.0, -1.75, 10.0, 0)])
    frame.loc[1, col] = value
    with pytest.raises(DataError) as err:
        warner.step(frame, egos=[1])
    assert err.value.field == col and "vehicle 2" in str(err.value)


@pytest.mark.parametrize("kernel", ["mi", "mi_displacement"])
def test_warner_incremental_mi_equals_a_full_recomputation(kernel):
    """The online cache equals the offline computation, with the kernel's signal."""
    from lcew.kernels.adjacency import MiConfig, mi_adjacency, mi_config_for, mi_lookback

    rng = np.random.default_rng(3)
    cfg = warner_config(
        obs_frames=6,
        horizon=5,
        kernel=kernel,
        mi=default(MiConfig, window=12, min_samples=5),
        warning=default(WarningConfig, kind="lcew"),
    )
    warner = Warner(cfg, predictor=lambda x, a, m: constant_velocity(x, 5) * m[:, None, None, :])
    walks = np.cumsum(rng.normal(0, 0.3, size=(30, 5, 2)), axis=0)
    for t in range(30):
        present = [v for v in range(5) if not (v == 4 and t < 20)]  # vehicle 4 joins late
        rows = [
            (v + 1, 10.0 * v + t + walks[t, v, 0], -1.75 + 0.1 * walks[t, v, 1], 10.0, 0) for v in present
        ]
        warner.step(_frame(rows), egos=[1])
    ids = warner.last_roi[1]
    got = warner._mi_sequences([ids])[0]
    back = mi_lookback(cfg.mi)
    pos, valid = warner._positions(ids, cfg.obs_frames + back)
    steps = np.arange(back, back + cfg.obs_frames)
    full = mi_adjacency(pos, valid, steps, mi_config_for(kernel, cfg.mi), keys=ids)
    np.testing.assert_allclose(got, full, atol=1e-6)
    assert 5 in ids


def test_offline_warn_command_over_a_recording(extracted, tmp_path, compose):
    """`lcew-warn warning.kind=ttc` over the short recording's LC processes."""
    from lcew.pipeline.warn import run

    folder, summary = extracted
    out = run(
        compose(
            "warn",
            [
                f"extracted_dir={folder / 'extracted'}",
                "warning.kind=ttc",
                f"out_file={tmp_path / 'w.parquet'}",
                "progress=false",
                "max_events=3",
            ],
        )
    )
    events = pd.read_parquet(folder / "extracted" / "events.parquet").head(3)
    expected = int((events["end_frame"] - events["start_frame"] + 1).sum())
    assert len(out) == expected  # one row per ego and frame
    assert set(out["source"]) == {"ttc"}
    assert set(out.loc[out["warn"], "location"]) <= {"front", "rear"}
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "w.parquet"), out)


def test_compiled_pair_test_equals_the_numpy_oracle_and_shapely():
    """All pairs x frames of random traffic, per-pair THW buffers, one rear box extended."""
    from lcew.risk.compiled import obb_pair_hits
    from lcew.risk.warnings import pair_hits_numpy

    rng = np.random.default_rng(4)
    n, f = 30, 12
    centre = np.stack([rng.uniform(0, 40, (n, f)), rng.uniform(-6, 0, (n, f))], axis=-1)
    psi = rng.uniform(-0.6, 0.6, (n, f))
    speed = rng.uniform(-1, 8, (n, f))
    length, width = rng.uniform(3.5, 6, n), rng.uniform(1.6, 2.2, n)
    i, j = np.triu_indices(n, 1)
    thw = rng.choice([0.0, 0.6], size=len(i))
    fast = obb_pair_hits(centre, psi, speed, length, width, thw, i, j)
    np.testing.assert_array_equal(fast, pair_hits_numpy(centre, psi, speed, length, width, thw, i, j))
    assert 0.01 < fast.mean() < 0.5
    for p in rng.choice(len(i), 300, replace=False):  # shapely on the extended boxes
        for k in range(f):
            a, b = (i[p], j[p]) if centre[i[p], k, 0] <= centre[j[p], k, 0] else (j[p], i[p])
            c_rear, l_rear = extend_forward(centre[a, k], psi[a, k], length[a], speed[a, k], thw[p])
            ref = box(*c_rear, psi[a, k], l_rear, width[a]).intersects(
                box(*centre[b, k], psi[b, k], length[b], width[b])
            )
            assert fast[p, k] == ref


@pytest.mark.parametrize("scope", ["lateral", "all"])
def test_skipping_pairs_out_of_reach_leaves_every_conflict_unchanged(scope):
    """pair_conflicts puts only the pairs whose grown path boxes meet through the OBB test: on
    queues of 60 vehicles with headways near the reach (boxes just touching, just apart), trucks,
    lane changers and reversing cars, its conflicts equal those of every pair tested."""
    import dataclasses

    cfg = dataclasses.replace(WARNING, buffer_scope=scope)
    rng = np.random.default_rng(11)
    hits = 0
    for _ in range(20):
        n, frames, n_past = 60, 26, 5
        lane = rng.integers(0, 3, n)
        length, width = rng.uniform(3.5, 12, n), rng.uniform(1.6, 2.5, n)
        speed0 = rng.uniform(-0.5, 12, n)
        s0 = np.cumsum(rng.choice([4.0, 6.0, 8.0, 20.0], n) * rng.uniform(0.9, 1.1, n))
        v = np.stack([speed0 * rng.uniform(0.5, 1.5, n), rng.normal(0, 0.6, n)], -1)
        k = 0.1 * (np.arange(frames) - n_past)
        paths = np.stack([s0, -1.75 - 3.5 * lane], -1)[:, None] + k[None, :, None] * v[:, None]
        psi0 = rng.normal(0, 0.05, n)
        args = (paths, n_past, length, width, psi0, speed0, lane, cfg)
        fast, every = pair_conflicts(*args), pair_conflicts(*args, skip_unreachable=False)
        for field in ("pairs", "lateral", "hit", "ongoing", "onset"):
            np.testing.assert_array_equal(getattr(fast, field), getattr(every, field))
        hits += int(every.hit.any(axis=1).sum())
    assert hits > 100  # the scenes hold conflicts the skip could have lost


def test_the_egos_of_a_step_batched_get_the_decisions_each_gets_alone():
    """lcew_warnings over ROIs of 2-50 vehicles (one kernel call for all their pairs) equals
    lcew_warning per ROI, decision for decision, and some of them warn."""
    from lcew.risk.warnings import lcew_warnings

    rng = np.random.default_rng(8)
    rois, futures, pasts = [], [], []
    for n in (2, 7, 50, 1, 23, 12):
        s = np.sort(rng.uniform(-80, 40, n))
        s[0], lane = 0.0, rng.integers(0, 3, n)
        v_s, v_d = rng.uniform(0, 12, n), rng.normal(0, 0.5, n)
        roi = RoiState(np.arange(n) + 100 * n, s, -1.75 - 3.5 * lane, v_s, v_d, rng.normal(0, 0.03, n),
                       rng.uniform(3.5, 10, n), np.full(n, 1.8), lane)  # fmt: skip
        rois.append(roi)
        futures.append(_cv_future(roi, 20))
        pasts.append(_cv_past(roi, 5))
    batched = lcew_warnings(rois, futures, WARNING, pasts)
    alone = [lcew_warning(r, f, WARNING, past=p) for r, f, p in zip(rois, futures, pasts)]
    assert batched == alone and sum(d.warn for d in alone) >= 2


def test_rois_sharing_vehicles_with_their_own_futures_test_each_shared_pair_once_alike():
    """A queue's egos share most ROI vehicles; with constant-velocity futures (a vehicle's own)
    each distinct pair is tested once: every ROI's conflicts equal its own test's. A vehicle
    whose future differs between ROIs (the graph model's) keeps every ROI's pairs its own."""
    from lcew.risk.warnings import pair_conflicts_many

    rng = np.random.default_rng(3)
    n, n_past = 70, 5
    lane = rng.integers(0, 3, n)
    every = RoiState(np.arange(n) + 1000, np.sort(rng.uniform(-150, 80, n)), -1.75 - 3.5 * lane,
                     rng.uniform(0, 6, n), np.where(rng.random(n) < 0.2, 0.7, 0.0), rng.normal(0, 0.03, n),
                     rng.uniform(3.5, 10, n), np.full(n, 1.8), lane)  # fmt: skip
    paths = np.concatenate([_cv_past(every, n_past), np.stack([every.s, every.d], -1)[:, None],
                            _cv_future(every, 20)], axis=1)  # fmt: skip
    scenes, ids = [], []
    for ego in rng.choice(n, 9, replace=False):
        members = np.sort(rng.choice(np.delete(np.arange(n), ego), 35, replace=False))
        rows = np.concatenate([[ego], members])
        scenes.append((paths[rows], every.length[rows], every.width[rows], every.psi_rel[rows],
                       every.v_s[rows], every.lane[rows]))  # fmt: skip
        ids.append(every.ids[rows])
    fields = ("pairs", "lateral", "hit", "ongoing", "onset")
    for variant in ("shared", "one ROI's future differs"):
        if variant != "shared":
            changed = list(scenes[0])
            changed[0] = changed[0].copy()
            changed[0][1, -1, 0] += 0.5
            scenes[0] = tuple(changed)
        batched = pair_conflicts_many(scenes, n_past, WARNING, ids=ids)
        alone = [pair_conflicts_many([sc], n_past, WARNING)[0] for sc in scenes]
        for b, a in zip(batched, alone):
            for f in fields:
                np.testing.assert_array_equal(getattr(b, f), getattr(a, f))
    assert sum(int((c.onset > 0).sum()) for c in alone) > 5  # conflicts to get right


# -- the conflict / onset definition (one for truth, predictions, the Warner, the closed loop) --


def _cv_past(roi, frames):
    k = np.arange(-frames, 0)[None, :]
    return np.stack(
        [roi.s[:, None] + roi.v_s[:, None] * 0.1 * k, roi.d[:, None] + roi.v_d[:, None] * 0.1 * k], axis=-1
    )


def _first_overlap_shapely(path_r, psi_r, len_r, path_f, psi_f, len_f, extra):
    """First frame (1-based) where the rear box, lengthened forward by ``extra``, meets the front one."""
    for f in range(path_r.shape[0]):
        u = np.array([np.cos(psi_r[f]), np.sin(psi_r[f])])
        c = path_r[f] + 0.5 * extra * u
        if box(*c, psi_r[f], len_r + extra, 1.8).intersects(box(*path_f[f], psi_f[f], len_f, 1.8)):
            return f + 1
    return None


def test_a_conflict_already_present_at_t0_is_ongoing_not_a_warning():
    # two cars side by side, boxes overlapping laterally (a sublane graze), both keep going
    roi = _roi([(1, 0.0, -1.75, 5.0, 0.0, 0), (2, 1.0, -3.2, 5.0, 0.0, 1)])
    w = lcew_warning(roi, _cv_future(roi, 20), WARNING, past=_cv_past(roi, 5))
    assert not w.warn and w.ongoing == 1
    # one that conflicted only 0.3 s ago (in the look-back) is ongoing too
    roi = _roi([(1, 0.0, -1.75, 5.0, 0.0, 0), (2, 1.0, -3.6, 5.0, -1.0, 1)])
    past = _cv_past(roi, 5)
    assert (
        pair_conflicts(
            np.concatenate([past, np.stack([roi.s, roi.d], -1)[:, None]], 1),
            5,
            roi.length,
            roi.width,
            roi.psi_rel,
            roi.v_s,
            roi.lane,
            default(WarningConfig),
        )
        .hit[0, :5]
        .any()
    )
    assert not lcew_warning(roi, _cv_future(roi, 20), WARNING, past=past).warn


def test_staged_cut_in_ahead_of_a_target_lane_follower_is_a_rear_onset_at_the_right_frame():
    # the ego (lane 0) moves right into lane 1 just ahead of a faster follower there
    roi = _roi([(1, 0.0, -2.2, 8.0, -1.2, 0), (2, -11.0, -5.25, 10.0, 0.0, 1)])
    future = _cv_future(roi, 20)
    w = lcew_warning(roi, future, WARNING, past=_cv_past(roi, 5))
    psi_ego = np.full(20, np.arctan2(-1.2, 8.0))
    expected = _first_overlap_shapely(
        future[1], np.zeros(20), 4.5, future[0], psi_ego, 4.5, extra=10.0 * 0.6
    )  # the follower's current speed x THW
    assert expected is not None and 1 < expected <= 20
    assert w.warn and w.location == "rear" and w.first_frame == expected and w.pair == (1, 2)


def test_closing_on_a_slower_leader_in_the_same_lane_is_a_front_onset_on_physical_overlap():
    roi = _roi([(1, 0.0, -1.75, 12.0, 0.0, 0), (2, 10.0, -1.75, 4.0, 0.0, 0)])
    w = lcew_warning(roi, _cv_future(roi, 20), WARNING, past=_cv_past(roi, 5))
    # same lane, nobody changes lane: no buffer; the 5.5 m bumper gap closes at 8 m/s
    assert w.warn and w.location == "front" and w.direct
    assert w.first_frame == int(np.ceil(5.5 / 8.0 / 0.1))


def test_buffer_scope_all_is_the_literal_reading_for_comparison():
    # same-lane following 7.5 m behind at +2 m/s: physically 3.75 s away, with the 6 m buffer 0.75 s
    roi = _roi([(1, 0.0, -1.75, 10.0, 0.0, 0), (2, 12.0, -1.75, 8.0, 0.0, 0)])
    lateral = lcew_warning(roi, _cv_future(roi, 20), WARNING, past=_cv_past(roi, 5))
    literal = lcew_warning(
        roi, _cv_future(roi, 20), default(WarningConfig, buffer_scope="all"), past=_cv_past(roi, 5)
    )
    assert not lateral.warn
    assert literal.warn and literal.first_frame == int(np.ceil(1.5 / 2.0 / 0.1))


def test_placebo_warns_at_its_rate_independently_of_who_else_is_asked():
    cfg = default(WarningConfig, kind="placebo", placebo_rate=0.07, placebo_front_share=0.3, placebo_seed=4)
    roi = _roi([(5, 0.0, -1.75, 10.0, 0.0, 0)])
    draws = [placebo_warning(roi, cfg, frame) for frame in range(20_000)]
    rate = np.mean([w.warn for w in draws])
    assert abs(rate - 0.07) < 4 * np.sqrt(0.07 * 0.93 / 20_000)
    front = np.mean([w.location == "front" for w in draws if w.warn])
    assert abs(front - 0.3) < 0.05
    assert placebo_warning(roi, cfg, 123) == draws[123]  # seeded by (seed, ego, frame)


@pytest.mark.parametrize("min_step_m, expect_conflict", [(0.5, True), (1.0, False)])
def test_heading_config_turns_a_slowly_drifting_box_or_keeps_it(min_step_m, expect_conflict):
    """A car drifting at 20 degrees towards its neighbour (0.2 m apart): with the default
    minimum chord (0.5 m) its box turns with the path and reaches the neighbour; with 1 m the
    heading is kept and the boxes stay 2 cm apart — the warning config is what decides."""
    from lcew.risk.warnings import WarningConfig, pair_conflicts

    k = np.arange(6)
    a = np.column_stack([0.1 * k, -0.0364 * k])  # t0 then 5 future frames
    b = np.column_stack([0.1 * k, np.full(6, -2.0)])
    paths = np.stack([a, b])
    cfg = default(WarningConfig, horizon=5, heading_min_step_m=min_step_m, thw_buffer_s=0.0)
    pc = pair_conflicts(
        paths, 0, np.array([4.6, 4.6]), np.array([1.8, 1.8]), np.zeros(2), np.ones(2), np.array([0, 1]), cfg
    )
    assert bool(pc.hit[0].any()) == expect_conflict
