"""Predictors: fast_dev_run per model, learning on a tiny set, permutation equivariance,
baselines and metrics by hand."""

from __future__ import annotations

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from lcew.kernels.adjacency import MiConfig, adjacency, normalize
from lcew.models.baselines import constant_acceleration, constant_velocity
from lcew.models.data import SampleSet, make_datamodule, pad_batch
from lcew.models.metrics import error_sums, finalize
from lcew.pipeline.defaults import default, predictor

T_OBS, F = 8, 6


def synthetic_set(n_samples: int, seed: int, noise: float = 0.0, kernel: str = "l2") -> SampleSet:
    """Vehicles at constant speeds in 3 lanes, 2..6 per sample (variable graph sizes); the
    adjacency of ``kernel`` (l2 | l | mi) over the observed window."""
    rng = np.random.default_rng(seed)
    obs, fut, adj, origin = [], [], [], []
    for _ in range(n_samples):
        n = int(rng.integers(2, 7))
        speed = rng.uniform(0.2, 0.6, size=(n, 1))  # metres per step
        t = np.arange(-(T_OBS - 1), F + 1)[None, :]
        s = speed * t + rng.uniform(-30, 30, size=(n, 1))
        d = np.repeat(-1.75 - 3.5 * rng.integers(0, 3, size=(n, 1)), t.shape[1], axis=1)
        pos = np.stack([s, d], axis=-1) + noise * rng.normal(size=(n, t.shape[1], 2))
        last = pos[:, T_OBS - 1]
        obs.append((pos[:, :T_OBS] - last[:, None]).astype(np.float32))
        fut.append((pos[:, T_OBS:] - last[:, None]).astype(np.float32))
        a = adjacency(
            kernel,
            pos[:, :T_OBS] + 0.05 * rng.normal(size=(n, T_OBS, 2)),
            np.ones((n, T_OBS), bool),
            np.arange(T_OBS),
            default(MiConfig, window=T_OBS, min_samples=5),
        )
        adj.append(normalize(a).astype(np.float32))
        origin.append(last.astype(np.float32))
    return SampleSet(np.arange(n_samples), np.array([len(o) for o in obs]), obs, fut, adj, origin)


def _datamodule(seed=0, kernel="l2"):
    sets = {
        "train": synthetic_set(48, seed, kernel=kernel),
        "val": synthetic_set(16, seed + 1, kernel=kernel),
        "test": synthetic_set(16, seed + 2, kernel=kernel),
    }
    return make_datamodule(sets, batch_size=8, seed=seed)


@pytest.mark.parametrize("kernel", ["l2", "l", "mi"])
def test_fast_dev_run_for_each_model(kernel):
    """Each model on its own kernel's adjacency: one step trains, and the kernel reaches the
    prediction (the same weights on another kernel's adjacency predict otherwise)."""
    torch.manual_seed(0)
    model = predictor(kernel, obs_frames=T_OBS, horizon=F)
    trainer = pl.Trainer(
        fast_dev_run=True, logger=False, enable_progress_bar=False, enable_model_summary=False
    )
    dm = _datamodule(kernel=kernel)
    trainer.fit(model, datamodule=dm)
    assert np.isfinite(float(trainer.callback_metrics["train_loss"]))
    model.eval()
    mine = dm.batches["val"][0]
    other = _datamodule(kernel="l2" if kernel != "l2" else "l").batches["val"][0]
    assert torch.equal(mine["x"], other["x"]) and not torch.allclose(mine["a"], other["a"])
    with torch.no_grad():
        a = model(mine["x"], mine["a"], mine["mask"])
        b = model(mine["x"], other["a"], mine["mask"])
    assert (a - b).abs().max() > 1e-4


def test_loss_falls_on_a_tiny_synthetic_set():
    pl.seed_everything(0)
    model = predictor("l2", obs_frames=T_OBS, horizon=F)
    dm = _datamodule()
    with torch.no_grad():
        before = float(torch.stack([model._loss(b) for b in dm.batches["val"]]).mean())
    trainer = pl.Trainer(
        max_epochs=15,
        logger=False,
        enable_progress_bar=False,
        enable_checkpointing=False,
        enable_model_summary=False,
    )
    trainer.fit(model, datamodule=dm)
    with torch.no_grad():
        after = float(torch.stack([model._loss(b) for b in dm.batches["val"]]).mean())
    assert after < 0.5 * before


def test_permuting_vehicles_permutes_predictions():
    torch.manual_seed(0)
    model = predictor("l2", obs_frames=T_OBS, horizon=F).eval()
    data = synthetic_set(1, seed=5)
    while data.n_agents[0] < 4:
        data = synthetic_set(1, seed=int(data.n_agents[0]) + 6)
    b = pad_batch(data.obs, data.fut, data.adj)
    perm = torch.randperm(int(data.n_agents[0]))
    bp = pad_batch(
        [data.obs[0][perm.numpy()]],
        [data.fut[0][perm.numpy()]],
        [data.adj[0][:, perm.numpy()][:, :, perm.numpy()]],
    )
    with torch.no_grad():
        y = model(b["x"], b["a"], b["mask"])
        yp = model(bp["x"], bp["a"], bp["mask"])
    torch.testing.assert_close(yp, y[..., perm], atol=1e-5, rtol=1e-5)


def test_padding_does_not_change_a_sample_prediction():
    torch.manual_seed(1)
    model = predictor("l2", obs_frames=T_OBS, horizon=F).eval()
    data = synthetic_set(6, seed=10)
    i = int(np.argmin(data.n_agents))
    alone = pad_batch([data.obs[i]], [data.fut[i]], [data.adj[i]])
    batched = pad_batch(data.obs, data.fut, data.adj)
    with torch.no_grad():
        y1 = model(alone["x"], alone["a"], alone["mask"])[0]
        y2 = model(batched["x"], batched["a"], batched["mask"])[i, :, :, : data.n_agents[i]]
    torch.testing.assert_close(y1, y2, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("kernel", ["l2", "mi"])
def test_the_traced_predictor_equals_the_eager_one_at_other_shapes(kernel):
    """The online warner's traced model: traced on 2 samples of 3 vehicles, it must predict
    what the eager model does for any batch and vehicle count (a trace that kept a shape
    would fail or differ here), padded vehicles included."""
    from lcew.models.predictor import Predictor, TracedPredictor

    torch.manual_seed(2)
    model = Predictor.of_module(predictor(kernel, obs_frames=T_OBS, horizon=F))
    traced = TracedPredictor(model, T_OBS)
    data = synthetic_set(7, seed=11, kernel=kernel)
    for pick in ([0], [1, 2, 3, 4, 5, 6], list(range(7))):
        b = pad_batch([data.obs[i] for i in pick], [data.fut[i] for i in pick], [data.adj[i] for i in pick])
        with torch.no_grad():
            eager = model(b["x"], b["a"], b["mask"])
        fast = traced(b["x"], b["a"], b["mask"])
        assert fast.shape == eager.shape
        torch.testing.assert_close(fast, eager, atol=1e-5, rtol=1e-5)


def test_constant_velocity_is_exact_on_constant_velocity_data():
    data = synthetic_set(8, seed=3)
    b = pad_batch(data.obs, data.fut, data.adj)
    pred = constant_velocity(b["x"], F) * b["mask"][:, None, None, :]
    torch.testing.assert_close(pred, b["y"], atol=1e-4, rtol=0)
    # constant acceleration is exact too (zero acceleration), and on accelerating data
    torch.testing.assert_close(
        constant_acceleration(b["x"], F) * b["mask"][:, None, None, :], b["y"], atol=1e-4, rtol=0
    )
    k = torch.arange(-(T_OBS - 1), F + 1, dtype=torch.float32)
    p = 0.3 * k + 0.05 * k**2
    x = (p[:T_OBS] - p[T_OBS - 1]).view(1, 1, T_OBS, 1).repeat(1, 2, 1, 1)
    y = (p[T_OBS:] - p[T_OBS - 1]).view(1, 1, F, 1).repeat(1, 2, 1, 1)
    torch.testing.assert_close(constant_acceleration(x, F), y, atol=1e-4, rtol=0)
    assert (constant_velocity(x, F) - y).abs().max() > 0.1


def test_metrics_by_hand():
    # one sample, two vehicles (the third is padding), horizon 2
    truth = torch.zeros(1, 2, 2, 3)
    pred = torch.zeros(1, 2, 2, 3)
    pred[0, 0, :, 0] = torch.tensor([3.0, 3.0])  # vehicle 0: 3 m off in x at both steps
    pred[0, 1, 1, 1] = 4.0  # vehicle 1: 4 m off in y at the last step
    pred[0, :, :, 2] = 100.0  # padding: must not count
    mask = torch.tensor([[True, True, False]])
    m = finalize(error_sums(pred, truth, mask))
    assert m["ade"] == pytest.approx((3 + 3 + 0 + 4) / 4)
    assert m["fde"] == pytest.approx((3 + 4) / 2)
    assert m["rmse_x"] == pytest.approx(np.sqrt((9 + 9) / 4))
    assert m["rmse_y"] == pytest.approx(np.sqrt(16 / 4))


def test_paired_verdicts_pair_seeds_and_decide_only_when_the_interval_excludes_zero():
    """MI − reference seed by seed: consistently lower -> better, consistently higher ->
    worse, mixed -> undecided; a seed one model lacks is left out; a kinematic baseline's one
    value serves every seed."""
    import pandas as pd

    from lcew.models.prediction_errors import paired_verdicts

    values = {
        "stgcnn_mi": {0: 1.0, 1: 1.1, 2: 0.9},
        "stgcnn": {0: 1.5, 1: 1.6, 2: 1.4, 3: 0.1},  # seed 3 has no MI partner
        "stgcnn_l": {0: 1.2, 1: 0.8, 2: 1.0},  # differences -0.2, +0.3, -0.1
        "cv": {0: 0.5},
    }
    long = pd.DataFrame(
        [(m, 20, seed, "all", "ade", v) for m, per in values.items() for seed, v in per.items()],
        columns=["model", "horizon", "seed", "vehicles", "metric", "value"],
    )
    v = paired_verdicts(long).set_index("reference")
    assert set(v["model"]) == {"stgcnn_mi"}  # no displacement model: its rows are left out
    assert v.loc["stgcnn", "verdict"] == "better" and v.loc["stgcnn", "seeds"] == 3
    assert v.loc["stgcnn", "difference"] == pytest.approx(-0.5)
    assert v.loc["stgcnn", "ci_high"] < 0
    assert v.loc["cv", "verdict"] == "worse" and v.loc["cv", "difference"] == pytest.approx(0.5)
    assert v.loc["stgcnn_l", "verdict"] == "undecided"
    assert v.loc["stgcnn_l", "ci_low"] < 0 < v.loc["stgcnn_l", "ci_high"]
    one = paired_verdicts(long[long["seed"] == 0]).set_index("reference")
    assert (one["verdict"] == "undecided (one seed)").all()  # even with a large difference
