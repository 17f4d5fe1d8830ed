"""Sample tensors and size-bucketed, padded batches for the trajectory predictors.

Each sample: its agents' observed positions relative to their own last observed position
(translation-invariant inputs, ``(2, T_obs, N)``), the future positions relative to the same
point (``(2, F, N)``), and the normalised adjacency of one kernel (eq. 3, ``(T_obs, N, N)``).

Variable graph sizes are batched by padding with masks, never by dropping vehicles. Samples
are sorted by size into buckets once (seeded), so a batch pads little, and batches are built
once at set-up with array operations — no per-sample Python work in the training loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lcew.data.extraction import read_extraction_meta
from lcew.data.samples import sample_windows
from lcew.errors import ConfigError
from lcew.kernels.adjacency import KERNELS, adjacency, normalize
from lcew.kernels.precompute import STORED_KERNELS
from lcew.kernels.precompute import load as load_adjacency

SPLITS = ("train", "val", "test")


@dataclass
class SampleSet:
    """All samples of one split, flat over agents (see :class:`lcew.data.samples.Windows`)."""

    sample_id: np.ndarray  # (S,)
    n_agents: np.ndarray  # (S,)
    obs: list[np.ndarray]  # per sample (N, T_obs, 2), relative to the last observed position
    fut: list[np.ndarray]  # per sample (N, F, 2)
    adj: list[np.ndarray]  # per sample (T_obs, N, N), normalised
    origin: list[np.ndarray]  # per sample (N, 2): last observed (s, d), to go back to the road


def load_samples(
    extracted_dir: Path, adjacency_file: Path, kernel: str, horizon: int, splits: tuple[str, ...] = SPLITS
) -> dict[str, SampleSet]:
    extracted_dir = Path(extracted_dir)
    meta = read_extraction_meta(extracted_dir)
    if horizon > meta.future_frames:
        raise ConfigError(
            "horizon",
            f"{horizon} frames is longer than the extracted futures "
            f"({meta.future_frames} frames, samples.future_frames)",
        )
    tracks = pd.read_parquet(
        extracted_dir / "tracks.parquet", columns=["scene", "track_id", "frame_id", "s", "d"]
    )
    samples = pd.read_parquet(extracted_dir / "samples.parquet").sort_values("sample_id")
    agents = pd.read_parquet(extracted_dir / "sample_agents.parquet")
    if kernel not in KERNELS:
        raise ConfigError("model.kernel", f"unknown kernel {kernel!r}; known: {', '.join(KERNELS)}")
    adj = load_adjacency(adjacency_file)
    if kernel in STORED_KERNELS and kernel not in adj.values:
        raise ConfigError(
            "model.kernel",
            f"adjacency file has no '{kernel}' kernel "
            f"(has {', '.join(adj.values) or 'none'}); rerun the mi stage with it "
            f"(grids.kernels in params.yaml, or lcew-mi 'kernels=[...,{kernel}]')",
        )
    by_id = {int(s): i for i, s in enumerate(adj.sample_id)}
    missing = set(samples["sample_id"].astype(int)) - set(by_id)
    if missing:
        raise ConfigError("adjacency", f"{len(missing)} samples have no adjacency; rerun the mi stage")
    t_obs = meta.obs_frames
    win = sample_windows(tracks, samples, agents, before=t_obs - 1, after=horizon)
    out = {}
    for split in splits:
        rows = np.flatnonzero(samples["split"].to_numpy() == split)
        ids = samples["sample_id"].to_numpy()[rows]
        obs, fut, adjs, origin = [], [], [], []
        k_of = {int(s): k for k, s in enumerate(win.sample_ids)}
        for sid in ids:
            pos, valid = win.sample(k_of[int(sid)])
            last = pos[:, t_obs - 1, :]
            obs.append((pos[:, :t_obs] - last[:, None]).astype(np.float32))
            fut.append((pos[:, t_obs : t_obs + horizon] - last[:, None]).astype(np.float32))
            if kernel in STORED_KERNELS:
                raw = adj.values[kernel][by_id[int(sid)]]
            else:  # closed-form: from the observed positions, as the mi stage would (float32)
                raw = adjacency(kernel, pos[:, :t_obs], valid[:, :t_obs], np.arange(t_obs)).astype(np.float32)
            adjs.append(normalize(raw).astype(np.float32))
            origin.append(last.astype(np.float32))
        out[split] = SampleSet(ids, np.array([len(o) for o in obs], dtype=np.int64), obs, fut, adjs, origin)
    return out


def pad_batch(obs, fut, adj) -> dict[str, torch.Tensor]:
    """Stack samples of different sizes into padded tensors with a node mask (``adj`` None:
    no adjacency, ``a`` None — for a predictor that reads none)."""
    b = len(obs)
    n = max(len(o) for o in obs)
    t_obs, horizon = obs[0].shape[1], fut[0].shape[1]
    x = np.zeros((b, 2, t_obs, n), dtype=np.float32)
    y = np.zeros((b, 2, horizon, n), dtype=np.float32)
    a = None if adj is None else np.zeros((b, t_obs, n, n), dtype=np.float32)
    mask = np.zeros((b, n), dtype=bool)
    for i, (o, f) in enumerate(zip(obs, fut)):
        k = len(o)
        x[i, :, :, :k] = o.transpose(2, 1, 0)
        y[i, :, :, :k] = f.transpose(2, 1, 0)
        if a is not None:
            a[i, :, :k, :k] = adj[i]
        mask[i, :k] = True
    return {
        "x": torch.from_numpy(x),
        "y": torch.from_numpy(y),
        "a": None if a is None else torch.from_numpy(a),
        "mask": torch.from_numpy(mask),
    }


def bucketed_batches(data: SampleSet, batch_size: int, seed: int) -> list[dict[str, torch.Tensor]]:
    """Size-sorted batches (ties in random, seeded order), padded once."""
    rng = np.random.default_rng(seed)
    order = np.lexsort((rng.permutation(len(data.n_agents)), data.n_agents))
    batches = []
    for lo in range(0, len(order), batch_size):
        idx = order[lo : lo + batch_size]
        batch = pad_batch([data.obs[i] for i in idx], [data.fut[i] for i in idx], [data.adj[i] for i in idx])
        batch["sample_id"] = torch.as_tensor(data.sample_id[idx].astype(np.int64))
        batches.append(batch)
    return batches


class BatchList(torch.utils.data.Dataset):
    def __init__(self, batches):
        self.batches = batches

    def __len__(self) -> int:
        return len(self.batches)

    def __getitem__(self, i):
        return self.batches[i]


class EpochShuffle(torch.utils.data.Sampler):
    """A permutation of the batches drawn from (seed, epoch) alone — Lightning calls
    ``set_epoch`` before every epoch — so that a run resumed at epoch e sees the order an
    uninterrupted run saw there (a generator advanced epoch by epoch restarts at resume)."""

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self.epoch = n, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        # a generator: the order is drawn at the first batch, after Lightning's set_epoch (on a
        # resume it makes the loader's iterator before it sets the epoch)
        g = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        yield from torch.randperm(self.n, generator=g).tolist()


def make_datamodule(sets: dict[str, SampleSet], batch_size: int, seed: int):
    import lightning.pytorch as pl

    class SampleDataModule(pl.LightningDataModule):
        def __init__(self):
            super().__init__()
            self.batches = {k: bucketed_batches(v, batch_size, seed) for k, v in sets.items()}

        def _loader(self, split: str, shuffle: bool):
            data = BatchList(self.batches[split])
            sampler = EpochShuffle(len(data), seed) if shuffle else None
            return torch.utils.data.DataLoader(data, batch_size=None, sampler=sampler)

        def train_dataloader(self):
            return self._loader("train", True)

        def val_dataloader(self):
            return self._loader("val", False)

        def test_dataloader(self):
            return self._loader("test", False)

    return SampleDataModule()
