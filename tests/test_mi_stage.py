"""The `mi` stage end to end on the short recording's extraction."""

from __future__ import annotations

import json

import mlflow
import numpy as np
import pandas as pd
import pytest
import torch

from lcew.kernels.adjacency import MiConfig, mi_adjacency
from lcew.kernels.precompute import load


@pytest.fixture(scope="module")
def adjacency_run(adjacency):
    extracted_dir, adj_file, summary = adjacency
    return extracted_dir.parent, adj_file.parent, summary


def test_every_sample_has_every_kernel(adjacency_run):
    folder, tmp, summary = adjacency_run
    samples = pd.read_parquet(folder / "extracted" / "samples.parquet")
    adj = load(tmp / "adj.pt")
    assert set(adj.values) == {"mi"}  # L2 and L are recomputed where they are used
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


def test_event_sharing_gives_the_same_values_as_one_sample_alone(adjacency_run):
    """The per-event shortcut must equal a direct computation on one sample's own window."""
    from lcew.data.samples import sample_windows

    folder, tmp, _ = adjacency_run
    ex = folder / "extracted"
    tracks = pd.read_parquet(ex / "tracks.parquet", columns=["scene", "track_id", "frame_id", "s", "d"])
    samples = pd.read_parquet(ex / "samples.parquet")
    agents = pd.read_parquet(ex / "sample_agents.parquet")
    adj = load(tmp / "adj.pt")
    k = int(np.argmax(adj.n_agents))  # the largest sample
    sid = adj.sample_id[k]
    t_obs, cfg = adj.obs_frames, MiConfig()
    one = samples[samples["sample_id"] == sid]
    win = sample_windows(
        tracks, one, agents[agents["sample_id"] == sid], before=t_obs - 1 + cfg.window - 1, after=0
    )
    pos, valid = win.sample(0)
    steps = np.arange(cfg.window - 1, cfg.window - 1 + t_obs)
    tids = agents.loc[agents["sample_id"] == sid].sort_values("agent")["track_id"].to_numpy()
    np.testing.assert_allclose(
        adj.values["mi"][k], mi_adjacency(pos, valid, steps, cfg, keys=tids), atol=1e-6
    )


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


def test_mlflow_run_logs_cost_and_heatmaps(adjacency_run):
    runs = mlflow.search_runs(experiment_names=["test-mi/mi"], output_format="list")
    assert len(runs) == 1 and runs[0].info.status == "FINISHED"
    assert runs[0].data.metrics["ms_per_sample"] > 0
    arts = {a.path for a in mlflow.MlflowClient().list_artifacts(runs[0].info.run_id)}
    assert {"adjacency_heatmaps.png", "strongest_partners.json"} <= arts
