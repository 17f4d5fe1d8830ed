"""The `mi` stage end to end on the short recording's extraction."""

from __future__ import annotations

import json

import mlflow
import numpy as np
import pandas as pd
import pytest
import torch

from lcew.kernels.adjacency import MiConfig, mi_adjacency, mi_config_for, mi_lookback
from lcew.kernels.precompute import AdjacencySet, kernel_spread, load
from lcew.pipeline.defaults import default


@pytest.fixture(scope="module")
def adjacency_run(adjacency):
    extracted_dir, adj_file, summary = adjacency
    return extracted_dir.parent, adj_file.parent, summary


def test_every_sample_has_every_kernel(adjacency_run):
    folder, tmp, summary = adjacency_run
    samples = pd.read_parquet(folder / "extracted" / "samples.parquet")
    adj = load(tmp / "adj.pt")
    assert set(adj.values) == {"mi", "mi_displacement"}  # L2 and L are recomputed where used
    assert sorted(adj.sample_id) == sorted(samples["sample_id"])
    meta = json.loads((folder / "extracted" / "meta.json").read_text())
    for per in adj.values.values():
        for a, n in zip(per, adj.n_agents):
            assert a.shape == (meta["obs_frames"], n, n)
            assert np.isfinite(a).all() and (np.diagonal(a, axis1=1, axis2=2) == 0).all()
    assert json.loads((tmp / "mi.json").read_text()) == summary
    # loadable without pickle
    blob = torch.load(tmp / "adj.pt", weights_only=True)
    assert int(blob["offsets"][-1]) == blob["mi"].numel()


@pytest.mark.parametrize("kernel", ["mi", "mi_displacement"])
def test_event_sharing_gives_the_same_values_as_one_sample_alone(adjacency_run, kernel):
    """The per-event shortcut must equal a direct computation on one sample's own window, with
    the kernel's own signal."""
    from lcew.data.samples import sample_windows

    folder, tmp, _ = adjacency_run
    ex = folder / "extracted"
    tracks = pd.read_parquet(ex / "tracks.parquet", columns=["scene", "track_id", "frame_id", "s", "d"])
    samples = pd.read_parquet(ex / "samples.parquet")
    agents = pd.read_parquet(ex / "sample_agents.parquet")
    adj = load(tmp / "adj.pt")
    k = int(np.argmax(adj.n_agents))  # the largest sample
    sid = adj.sample_id[k]
    t_obs, cfg = adj.obs_frames, mi_config_for(kernel, default(MiConfig))
    one = samples[samples["sample_id"] == sid]
    win = sample_windows(
        tracks, one, agents[agents["sample_id"] == sid], before=t_obs - 1 + mi_lookback(cfg), after=0
    )
    pos, valid = win.sample(0)
    steps = np.arange(mi_lookback(cfg), mi_lookback(cfg) + t_obs)
    tids = agents.loc[agents["sample_id"] == sid].sort_values("agent")["track_id"].to_numpy()
    np.testing.assert_allclose(
        adj.values[kernel][k], mi_adjacency(pos, valid, steps, cfg, keys=tids), atol=1e-6
    )
    other = "mi_displacement" if kernel == "mi" else "mi"
    assert np.abs(adj.values[kernel][k] - adj.values[other][k]).max() > 0.05  # signals differ


@pytest.mark.parametrize("kernel", ["l2", "l"])
def test_closed_form_kernels_recomputed_at_load_equal_the_direct_computation(adjacency_run, kernel):
    """adjacency.pt holds MI only; the trainer's L2 / L come from the sample's own positions."""
    from lcew.data.samples import sample_windows
    from lcew.kernels.adjacency import adjacency, normalize
    from lcew.models.data import load_samples

    folder, tmp, _ = adjacency_run
    ex = folder / "extracted"
    sets = load_samples(ex, tmp / "adj.pt", kernel, horizon=15, splits=("test",))["test"]
    tracks = pd.read_parquet(ex / "tracks.parquet", columns=["scene", "track_id", "frame_id", "s", "d"])
    samples = pd.read_parquet(ex / "samples.parquet")
    agents = pd.read_parquet(ex / "sample_agents.parquet")
    t_obs = load(tmp / "adj.pt").obs_frames
    k = int(np.argmax(sets.n_agents))
    sid = sets.sample_id[k]
    win = sample_windows(
        tracks,
        samples[samples["sample_id"] == sid],
        agents[agents["sample_id"] == sid],
        before=t_obs - 1,
        after=0,
    )
    pos, valid = win.sample(0)
    raw = adjacency(kernel, pos, valid, np.arange(t_obs))
    assert raw.max() > 0
    np.testing.assert_array_equal(sets.adj[k], normalize(raw.astype(np.float32)).astype(np.float32))


def test_mlflow_run_logs_cost_and_heatmaps(adjacency_run, data_store):
    from lcew.pipeline.tracking import tracking_uri

    client = mlflow.MlflowClient(tracking_uri(data_store))
    runs = client.search_runs([client.get_experiment_by_name("test-mi/mi").experiment_id])
    assert len(runs) == 1 and runs[0].info.status == "FINISHED"
    assert runs[0].data.metrics["ms_per_sample"] > 0
    arts = {a.path for a in client.list_artifacts(runs[0].info.run_id)}
    assert {"adjacency_heatmaps.png", "strongest_partners.json"} <= arts


def test_kernel_spread_tells_a_flat_kernel_from_one_that_ranks_partners():
    """within_cv is 0 for an A with the same weight on every pair, whatever its level, and
    grows with how unequal the pairs of a sample are."""
    n, t = 5, 3
    flat = np.full((t, n, n), 2.0, dtype=np.float32)
    np.fill_diagonal(flat[-1], 0.0)
    ranked = np.zeros((t, n, n), dtype=np.float32)
    ranked[-1, 0, 1] = ranked[-1, 1, 0] = 3.0  # one strong partner, the rest 0
    adj = AdjacencySet(
        np.array([0, 1]), np.array([n, n]), t, {"flat": [flat, flat], "ranked": [ranked, ranked]}
    )
    spread = kernel_spread(adj, {0: "train", 1: "test"}).set_index(["kernel", "split"])
    assert spread.loc[("flat", "all"), "within_cv"] == pytest.approx(0.0)
    assert spread.loc[("flat", "all"), "mean"] == pytest.approx(2.0)
    assert spread.loc[("ranked", "all"), "within_cv"] == pytest.approx(3.0)  # sqrt(10 - 1)
    assert spread.loc[("ranked", "train"), "samples"] == 1


def test_mi_summary_logs_each_kernels_within_sample_spread(adjacency_run):
    _, _, summary = adjacency_run
    for kernel in ("mi", "mi_displacement", "l2", "l"):
        for split in ("all", "train", "test"):
            assert summary[f"{kernel}_within_sample_cv_{split}"] > 0
