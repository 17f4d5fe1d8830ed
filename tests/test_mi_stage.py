"""The `mi` stage end to end on the short recording's extraction."""

from __future__ import annotations

import json

import mlflow
import numpy as np
import pandas as pd
import pytest
import torch

from lcew.kernels.adjacency import MiConfig, l2_adjacency, mi_adjacency
from lcew.kernels.precompute import load


@pytest.fixture(scope="module")
def adjacency_run(adjacency):
    extracted_dir, adj_file, summary = adjacency
    return extracted_dir.parent, adj_file.parent, summary


def test_every_sample_has_every_kernel(adjacency_run):
    folder, tmp, summary = adjacency_run
    samples = pd.read_parquet(folder / "extracted" / "samples.parquet")
    adj = load(tmp / "adj.pt")
    assert set(adj.values) == {"mi", "l2", "l"}
    assert sorted(adj.sample_id) == sorted(samples["sample_id"])
    meta = json.loads((folder / "extracted" / "meta.json").read_text())
    for k, per in adj.values.items():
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
    k = int(np.argmax(adj.n_agents))                       # the largest sample
    sid = adj.sample_id[k]
    t_obs, cfg = adj.obs_frames, MiConfig()
    one = samples[samples["sample_id"] == sid]
    win = sample_windows(tracks, one, agents[agents["sample_id"] == sid],
                         before=t_obs - 1 + cfg.window - 1, after=0)
    pos, valid = win.sample(0)
    steps = np.arange(cfg.window - 1, cfg.window - 1 + t_obs)
    np.testing.assert_allclose(adj.values["mi"][k], mi_adjacency(pos, valid, steps, cfg), atol=1e-6)
    np.testing.assert_allclose(adj.values["l2"][k], l2_adjacency(pos, valid, steps), rtol=1e-6)


def test_mlflow_run_logs_cost_and_heatmaps(adjacency_run):
    runs = mlflow.search_runs(experiment_names=["test-mi/mi"], output_format="list")
    assert len(runs) == 1 and runs[0].info.status == "FINISHED"
    assert runs[0].data.metrics["ms_per_sample"] > 0
    arts = {a.path for a in mlflow.MlflowClient().list_artifacts(runs[0].info.run_id)}
    assert {"adjacency_heatmaps.png", "strongest_partners.json"} <= arts
