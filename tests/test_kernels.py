"""Interaction kernels against analytic values, scikit-learn, and their contracts."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.feature_selection import mutual_info_regression

from lcew.errors import ConfigError
from lcew.kernels.adjacency import (
    MiConfig,
    adjacency,
    l2_adjacency,
    l_adjacency,
    mi_adjacency,
    mi_adjacency_step,
    normalize,
)
from lcew.kernels.mutual_information import histogram_mi, ksg_mi
from lcew.pipeline.defaults import default


def _gaussian_pairs(rho, n, batch, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(batch, n))
    y = rho * x + np.sqrt(1 - rho**2) * rng.normal(size=(batch, n))
    return x, y


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
def test_ksg_approaches_the_analytic_gaussian_mi(rho):
    truth = -0.5 * np.log(1 - rho**2)
    errors = []
    for n in (50, 400):
        x, y = _gaussian_pairs(rho, n, batch=40, seed=1)
        errors.append(abs(ksg_mi(x, y, k=3).mean() - truth))
    assert errors[1] < 0.03  # close with 400 samples
    assert errors[1] <= errors[0] + 0.01  # and no worse than with 50


def test_ksg_matches_sklearn_mutual_info_regression():
    x, y = _gaussian_pairs(0.6, 30, batch=60, seed=2)
    y = np.tanh(y) + 0.1 * x**2  # nonlinear dependence too
    ours = ksg_mi(x, y, k=3)
    ref = np.array(
        [
            mutual_info_regression(x[b].reshape(-1, 1), y[b], n_neighbors=3, random_state=0)[0]
            for b in range(len(x))
        ]
    )
    np.testing.assert_allclose(ours, ref, atol=1e-9)


def test_adjacency_path_matches_sklearn_pairwise():
    """The batched all-pairs kernel equals max over the 4 sklearn estimates per pair."""
    rng = np.random.default_rng(3)
    n_veh, frames = 5, 30
    pos = np.cumsum(rng.normal(size=(n_veh, frames, 2)), axis=1)
    valid = np.ones((n_veh, frames), dtype=bool)
    cfg = default(MiConfig, window=30)
    a = mi_adjacency_step(pos, valid, cfg)
    for i in range(n_veh):
        for j in range(n_veh):
            if i == j:
                assert a[i, j] == 0
                continue
            ref = max(
                mutual_info_regression(
                    pos[i, :, u].reshape(-1, 1), pos[j, :, v], n_neighbors=3, random_state=0
                )[0]
                for u in (0, 1)
                for v in (0, 1)
            )
            assert a[i, j] == pytest.approx(ref, abs=1e-12)


def test_mi_adjacency_is_symmetric_zero_diagonal_and_finite():
    rng = np.random.default_rng(4)
    pos = np.cumsum(rng.normal(size=(6, 50, 2)), axis=1)
    valid = np.ones((6, 50), dtype=bool)
    valid[2, :35] = False  # a track that starts late: 15 samples
    valid[3, :45] = False  # too few samples: weight 0
    pos[4, :, :] = 7.0  # a constant series: weight 0
    a = mi_adjacency(pos, valid, np.array([40, 49]), default(MiConfig, window=30, min_samples=10))
    assert np.isfinite(a).all()
    np.testing.assert_array_equal(a, np.transpose(a, (0, 2, 1)))
    assert (np.diagonal(a, axis1=1, axis2=2) == 0).all()
    assert (a[:, 3, :] == 0).all() and (a[:, 4, :] == 0).all()
    assert (a[0, 2, [0, 1, 5]] == 0).all()  # at step 40 vehicle 2 has only 6 samples
    assert (a[1, 2, [0, 1, 5]] > 0).any()  # at step 49 it has 15


def test_online_step_equals_the_batch_last_step():
    rng = np.random.default_rng(5)
    pos = np.cumsum(rng.normal(size=(8, 45, 2)), axis=1)
    valid = np.ones((8, 45), dtype=bool)
    cfg = default(MiConfig)
    batch = mi_adjacency(pos, valid, np.arange(20, 45), cfg)
    np.testing.assert_array_equal(mi_adjacency_step(pos, valid, cfg), batch[-1])
    # and the step only looks at its own window: older history does not matter
    np.testing.assert_array_equal(mi_adjacency_step(pos[:, -30:], valid[:, -30:], cfg), batch[-1])


def test_need_mask_limits_work_not_values():
    rng = np.random.default_rng(6)
    pos = np.cumsum(rng.normal(size=(5, 40, 2)), axis=1)
    valid = np.ones((5, 40), dtype=bool)
    steps = np.arange(30, 40)
    need = np.zeros((10, 5, 5), dtype=bool)
    need[3:6, 1, 4] = True
    full = mi_adjacency(pos, valid, steps, default(MiConfig))
    part = mi_adjacency(pos, valid, steps, default(MiConfig), need=need)
    np.testing.assert_array_equal(part[3:6, 1, 4], full[3:6, 1, 4])
    np.testing.assert_array_equal(part[3:6, 4, 1], full[3:6, 4, 1])
    assert np.count_nonzero(part) == 6


def test_displacement_signal_ignores_a_common_trend():
    """Two independent walks on the same drift: positions look dependent, displacements less so."""
    rng = np.random.default_rng(7)
    t = np.arange(30)[None, :, None]
    pos = 10.0 * t + np.cumsum(rng.normal(size=(2, 30, 2)), axis=1)
    valid = np.ones((2, 30), dtype=bool)
    by_pos = mi_adjacency_step(pos, valid, default(MiConfig, signal="position"))[0, 1]
    by_disp = mi_adjacency_step(pos, valid, default(MiConfig, signal="displacement"))[0, 1]
    assert by_pos > by_disp


def test_histogram_mi_orders_dependence():
    weak, _ = _gaussian_pairs(0.0, 400, 20, 8)
    x, y = _gaussian_pairs(0.95, 400, 20, 9)
    independent = _gaussian_pairs(0.0, 400, 20, 10)[0]
    assert histogram_mi(x, y, bins=8).mean() > histogram_mi(weak, independent, bins=8).mean() + 0.5


def test_distance_kernels_by_hand():
    pos = np.array([[[0.0, 0.0]], [[3.0, 4.0]], [[3.0, 4.0]], [[np.nan, np.nan]]])
    valid = np.array([[True], [True], [True], [False]])
    a = l2_adjacency(pos, valid, np.array([0]))[0]
    assert a[0, 1] == pytest.approx(1 / 5) and a[1, 0] == pytest.approx(1 / 5)
    assert a[1, 2] == 0  # same position: 0, not inf
    assert (a[3] == 0).all() and (np.diag(a) == 0).all()
    b = l_adjacency(pos, valid, np.array([0]))[0]
    assert b[0, 1] == pytest.approx(1 / 3) and b[1, 2] == 0


def test_normalisation_of_eq3():
    a = np.array([[0.0, 2.0], [2.0, 0.0]])
    n = normalize(a)
    # A + I = [[1, 2], [2, 1]], degrees 3 and 3
    np.testing.assert_allclose(n, np.array([[1, 2], [2, 1]]) / 3)
    padded = normalize(np.pad(a, ((0, 1), (0, 1))), mask=np.array([True, True, False]))
    np.testing.assert_allclose(padded[:2, :2], n)
    assert (padded[2] == 0).all() and (padded[:, 2] == 0).all()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(estimator="kde"), "mi.estimator"),
        (dict(signal="speed"), "mi.signal"),
        (dict(k=0), "mi.k"),
        (dict(k=5, min_samples=5), "mi.min_samples"),
    ],
)
def test_bad_mi_config(kwargs, field):
    with pytest.raises(ConfigError) as err:
        default(MiConfig, **kwargs)
    assert err.value.field == field


def test_unknown_kernel():
    with pytest.raises(ConfigError, match="unknown kernel"):
        adjacency("gaussian", np.zeros((2, 3, 2)), np.ones((2, 3), bool), np.array([2]))


# -- ties, precision and the compiled kernel (against scikit-learn and the numpy oracle) -----


def _sklearn_max4(pi, pj):
    """a_ij the slow way: max over the 4 (s, d) x (s, d) sklearn estimates, i as x."""
    return max(
        mutual_info_regression(pi[:, u].reshape(-1, 1), pj[:, v], n_neighbors=3, random_state=0)[0]
        for u in (0, 1)
        for v in (0, 1)
    )


def _stop_and_go(n_veh, frames, seed, hold=8, round_to=None, offset=0.0):
    """Cars that creep and then stand still for ``hold`` frames at the end of the window."""
    rng = np.random.default_rng(seed)
    v = np.abs(rng.normal(1.0, 0.5, size=(n_veh, frames)))
    v[:, frames - hold :] = 0.0  # everybody stops: exact ties
    s = offset + np.cumsum(0.1 * v, axis=1) + 8.0 * np.arange(n_veh)[:, None]
    d = -1.75 + np.cumsum(rng.normal(0, 0.02, size=(n_veh, frames)), axis=1)
    d[:, frames - hold :] = d[:, frames - hold - 1 : frames - hold]
    pos = np.stack([s, d], axis=-1)
    return np.round(pos / round_to) * round_to if round_to else pos


def test_ksg_counts_exact_duplicates_as_sklearn_does():
    """Two series that rise and then hold: >= k exact joint duplicates (eps = 0)."""
    x = np.r_[np.arange(26.0) * 0.3, np.full(4, 25 * 0.3)]
    y = np.r_[np.arange(26.0) * 0.5 + np.sin(np.arange(26)), np.full(4, 25 * 0.5 + np.sin(25))]
    ref = mutual_info_regression(x.reshape(-1, 1), y, n_neighbors=3, random_state=0)[0]
    assert ref > 1.0
    assert ksg_mi(x, y, k=3)[0] == pytest.approx(ref, abs=1e-12)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("round_to", [None, 0.01, 0.1])
def test_stopped_and_rounded_positions_equal_sklearn(backend, round_to):
    pos = _stop_and_go(4, 30, seed=7, round_to=round_to)
    a = mi_adjacency_step(pos, np.ones((4, 30), dtype=bool), default(MiConfig, backend=backend))
    for i in range(4):
        for j in range(i + 1, 4):
            assert a[i, j] == pytest.approx(_sklearn_max4(pos[i], pos[j]), abs=1e-10)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_far_from_the_origin_with_centimetre_spread(backend):
    """s ~ 1000 m with 1-10 cm motion: the series are centred before any precision is lost."""
    rng = np.random.default_rng(11)
    frames = 30
    s = 1000.0 + np.cumsum(rng.uniform(0.001, 0.01, size=(3, frames)), axis=1)
    d = -5.25 + rng.normal(0, 0.03, size=(3, frames))
    pos = np.stack([s, d], axis=-1)
    a = mi_adjacency_step(pos, np.ones((3, frames), dtype=bool), default(MiConfig, backend=backend))
    for i, j in ((0, 1), (0, 2), (1, 2)):
        assert a[i, j] == pytest.approx(_sklearn_max4(pos[i], pos[j]), abs=1e-10)


def test_compiled_kernel_equals_the_numpy_oracle_on_awkward_histories():
    """Missing frames, late starts, stopped cars, rounded positions, displacements."""
    rng = np.random.default_rng(5)
    n_veh, frames = 9, 60
    pos = _stop_and_go(n_veh, frames, seed=5, hold=12, round_to=0.01, offset=800.0)
    valid = np.ones((n_veh, frames), dtype=bool)
    valid[0, :35] = False  # joins late: short common windows
    valid[1, 20:24] = False  # a gap
    valid[2, :50] = False  # too few samples -> 0
    pos[3] = pos[3, :1]  # constant -> 0
    keys = rng.permutation(100)[:n_veh]
    steps = np.arange(29, frames)
    for signal in ("position", "displacement"):
        fast = mi_adjacency(pos, valid, steps, default(MiConfig, signal=signal, backend="numba"), keys=keys)
        slow = mi_adjacency(pos, valid, steps, default(MiConfig, signal=signal, backend="numpy"), keys=keys)
        np.testing.assert_allclose(fast, slow, atol=1e-12)
        assert (fast[:, 2] == 0).all() and (fast[:, 3] == 0).all()
        assert (fast > 0).mean() > 0.3


def test_entries_do_not_depend_on_the_order_of_the_vehicles():
    pos = _stop_and_go(6, 30, seed=9, round_to=0.1)
    valid = np.ones((6, 30), dtype=bool)
    ids = np.array([17, 3, 99, 42, 5, 8])
    perm = np.array([4, 2, 0, 5, 1, 3])
    a = mi_adjacency(pos, valid, np.array([29]), default(MiConfig), keys=ids)[0]
    b = mi_adjacency(pos[perm], valid[perm], np.array([29]), default(MiConfig), keys=ids[perm])[0]
    np.testing.assert_array_equal(b, a[np.ix_(perm, perm)])
