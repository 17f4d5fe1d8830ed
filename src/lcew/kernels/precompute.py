"""The MI precomputation as a library call: adjacency sequences of every sample for every kernel.

Output ``adjacency.pt`` (``torch.load(..., weights_only=True)``), a dict of tensors:

``sample_id`` (S,) int64      the samples of ``samples.parquet``, in this order
``n_agents``  (S,) int64      N_k, agents of sample k (agent 0 = ego, order of sample_agents)
``offsets``   (S+1,) int64    sample k's values are ``[offsets[k], offsets[k+1])``, shaped
                              ``(obs_frames, N_k (N_k - 1) / 2)``: per observed step (oldest
                              first) the strict upper triangle of A_t, row-major
``obs_frames`` () int64
``mi``        float32 flat    raw (not normalised) MI adjacency on positions
``mi_displacement``           the same on displacements, when asked for (``kernels``)
``mi_settings`` dict          estimator, window, k, bins, min_samples of the MI kernels (models
                              trained on the file record them; evaluate / warn / simulate check)

Only MI is stored, and only its upper triangle (A is symmetric with a zero diagonal): L2 and
L are closed-form in the positions and cheaper to recompute where they are used
(:func:`lcew.models.data.load_samples`) than to store — 1/6 of storing all three in full.

MI is computed once per LC event over the union of its samples' agents and all steps any of
them needs, then sliced per sample: neighbouring anchors share most pairs and steps.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lcew.data.samples import TrackIndex, sample_windows
from lcew.kernels.adjacency import (
    MI_KERNELS,
    MiConfig,
    adjacency,
    mi_adjacency,
    mi_config_for,
    mi_lookback,
    mi_settings,
)
from lcew.progress import StatusLine

log = logging.getLogger(__name__)


@dataclass
class AdjacencySet:
    sample_id: np.ndarray
    n_agents: np.ndarray
    obs_frames: int
    values: dict[str, list[np.ndarray]]  # kernel -> per-sample (T, N, N)
    #: the MI settings the MI kernels were computed with (:func:`mi_settings`); None: not recorded
    mi_settings: dict | None = None

    def offsets(self) -> np.ndarray:
        """Start of each sample's stored upper triangles in the flat array."""
        n = self.n_agents
        return np.concatenate([[0], np.cumsum(self.obs_frames * (n * (n - 1) // 2))])


#: kernels written to adjacency.pt; the others are recomputed from positions
STORED_KERNELS = tuple(MI_KERNELS)


def precompute(
    tracks: pd.DataFrame,
    samples: pd.DataFrame,
    agents: pd.DataFrame,
    obs_frames: int,
    kernels: tuple[str, ...],
    mi_cfg: MiConfig,
    *,
    n_jobs: int = 1,
    progress: bool = True,
) -> AdjacencySet:
    """Adjacency sequences of all samples (see module doc)."""
    from joblib import Parallel, delayed
    from tqdm import tqdm

    samples = samples.sort_values("sample_id", ignore_index=True)
    agents = agents.sort_values(["sample_id", "agent"], ignore_index=True)
    n_agents = agents.groupby("sample_id").size().reindex(samples["sample_id"]).to_numpy()
    values: dict[str, list[np.ndarray]] = {k: [None] * len(samples) for k in kernels}

    # distance kernels: straight from each sample's own observed window
    dist_kernels = [k for k in kernels if k not in MI_KERNELS]
    if dist_kernels:
        win = sample_windows(tracks, samples, agents, before=obs_frames - 1, after=0)
        steps = np.arange(obs_frames)
        for i in range(len(samples)):
            pos, valid = win.sample(i)
            for k in dist_kernels:
                values[k][i] = adjacency(k, pos, valid, steps).astype(np.float32)

    mi_kernels = [k for k in kernels if k in MI_KERNELS]
    if mi_kernels:
        index = TrackIndex.build(tracks, ("s", "d"))  # once, not once per event
        back = mi_lookback(mi_cfg)  # frames before a step any MI kernel reads
        jobs = []
        for _, group in samples.groupby("event_id", sort=True):
            ev_agents = agents[agents["sample_id"].isin(group["sample_id"])]
            union = np.unique(ev_agents["track_id"].to_numpy())
            t_hi, t_lo = int(group["t0"].max()), int(group["t0"].min()) - obs_frames + 1
            look = t_hi - t_lo + back
            pseudo = pd.DataFrame({"sample_id": [0], "scene": [group["scene"].iloc[0]], "t0": [t_hi]})
            pseudo_agents = pd.DataFrame({"sample_id": 0, "agent": np.arange(len(union)), "track_id": union})
            w = sample_windows(None, pseudo, pseudo_agents, before=look, after=0, index=index)
            steps = np.arange(back, look + 1)  # frames t_lo .. t_hi
            # only the (step, i, j) that some sample of the event uses
            need = np.zeros((len(steps), len(union), len(union)), dtype=bool)
            for sid, t0 in zip(group["sample_id"], group["t0"]):
                idx = np.searchsorted(union, ev_agents.loc[ev_agents["sample_id"] == sid, "track_id"])
                first = t0 - obs_frames + 1 - t_lo
                need[first : first + obs_frames, idx[:, None], idx[None, :]] = True
            jobs.append((group, ev_agents, union, t_lo, w.values, w.valid, steps, need))
        index = {sid: i for i, sid in enumerate(samples["sample_id"].to_numpy())}
        status = StatusLine(log, every_s=30.0)
        for kernel in mi_kernels:  # each MI kernel: the same windows, its own signal
            cfg = mi_config_for(kernel, mi_cfg)
            run = Parallel(n_jobs=n_jobs, return_as="generator")(
                delayed(mi_adjacency)(vals, valid, steps, cfg, need=need, keys=union)
                for (_, _, union, _, vals, valid, steps, need) in jobs
            )
            for done, ((group, ev_agents, union, t_lo, *_), a_event) in enumerate(
                tqdm(
                    zip(jobs, run),
                    total=len(jobs),
                    desc=f"{kernel} per LC event",
                    disable=not progress,
                    mininterval=2,
                ),
                start=1,
            ):
                if not progress:
                    status("%s: %d of %d LC events", kernel, done, len(jobs))
                for sid, t0 in zip(group["sample_id"], group["t0"]):
                    tids = ev_agents.loc[ev_agents["sample_id"] == sid, "track_id"].to_numpy()
                    idx = np.searchsorted(union, tids)
                    first = t0 - obs_frames + 1 - t_lo
                    a = a_event[first : first + obs_frames]
                    values[kernel][index[sid]] = a[:, idx][:, :, idx].astype(np.float32)
    settings = mi_settings(mi_cfg) if mi_kernels else None
    return AdjacencySet(samples["sample_id"].to_numpy(), n_agents, obs_frames, values, settings)


def save(adj: AdjacencySet, path: Path) -> None:
    import torch

    blob = {
        "sample_id": torch.tensor(np.asarray(adj.sample_id), dtype=torch.int64),
        "n_agents": torch.tensor(np.asarray(adj.n_agents), dtype=torch.int64),
        "offsets": torch.tensor(adj.offsets(), dtype=torch.int64),
        "obs_frames": torch.tensor(adj.obs_frames, dtype=torch.int64),
    }
    for k in STORED_KERNELS:
        if k in adj.values:
            upper = [a[:, *np.triu_indices(a.shape[-1], 1)].ravel() for a in adj.values[k]]
            blob[k] = torch.from_numpy(np.concatenate(upper).astype(np.float32))
    if adj.mi_settings is not None:
        blob["mi_settings"] = dict(adj.mi_settings)
    torch.save(blob, path)


def read_mi_settings(path: Path) -> dict | None:
    """The MI settings stored in an adjacency file (None: none stored), without reading its
    tensors (memory-mapped)."""
    import torch

    blob = torch.load(path, weights_only=True, mmap=True)
    settings = blob.get("mi_settings")
    return None if settings is None else dict(settings)


def load(path: Path) -> AdjacencySet:
    import torch

    blob = torch.load(path, weights_only=True)
    n = blob["n_agents"].numpy()
    t = int(blob["obs_frames"])
    off = blob["offsets"].numpy()
    values = {}
    for k in STORED_KERNELS:
        if k not in blob:
            continue
        flat = blob[k].numpy()
        values[k] = []
        for i in range(len(n)):
            a = np.zeros((t, n[i], n[i]), dtype=np.float32)
            iu = np.triu_indices(n[i], 1)
            a[:, iu[0], iu[1]] = flat[off[i] : off[i + 1]].reshape(t, -1)
            a[:, iu[1], iu[0]] = a[:, iu[0], iu[1]]
            values[k].append(a)
    settings = blob.get("mi_settings")
    return AdjacencySet(blob["sample_id"].numpy(), n, t, values, None if settings is None else dict(settings))


def kernel_spread(adj: AdjacencySet, split_of: dict[int, str] | None = None) -> pd.DataFrame:
    """How much a kernel tells the vehicles of a sample apart: the spread of a_ij over the
    pairs of each sample at its last observed step (raw values), summarised per sample set.

    ``within_std`` is the mean over samples of that standard deviation, ``within_cv`` the
    mean of std / mean (scale-free, so kernels compare); a kernel that gives every pair of a
    sample about the same weight (a flat ``A``) has ``within_cv`` near 0 however large its
    mean. ``between_std``: the spread of the sample means (what varies between samples)."""
    rows = []
    split_of = split_of or {}
    splits = np.array([split_of.get(int(s), "all") for s in adj.sample_id])
    for kernel, per in adj.values.items():
        stats = []
        for a in per:
            iu = np.triu_indices(a.shape[-1], 1)
            v = a[-1][iu].astype(np.float64)
            if len(v) == 0:
                stats.append((np.nan, np.nan, np.nan))
                continue
            mean, std = v.mean(), v.std()
            stats.append((mean, std, std / mean if mean > 0 else np.nan))
        st = np.array(stats).reshape(-1, 3)
        for split in ["all", *sorted(set(splits) - {"all"})]:
            sel = np.ones(len(st), dtype=bool) if split == "all" else splits == split
            m = st[sel]
            rows.append(
                {
                    "kernel": kernel,
                    "samples": int(sel.sum()),
                    "split": split,
                    "mean": float(np.nanmean(m[:, 0])),
                    "within_std": float(np.nanmean(m[:, 1])),
                    "within_cv": float(np.nanmean(m[:, 2])),
                    "between_std": float(np.nanstd(m[:, 0])),
                }
            )
    return pd.DataFrame(rows)


def heatmap_figure(adj: AdjacencySet, positions: list[int], sample_ids: list[int]):
    """Fig. 8b/9b-style heatmaps of each kernel at the last observed step, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kernels = list(adj.values)
    fig, axes = plt.subplots(
        len(positions), len(kernels), figsize=(4 * len(kernels), 3.6 * len(positions)), squeeze=False
    )
    for row, (i, sid) in enumerate(zip(positions, sample_ids)):
        for col, k in enumerate(kernels):
            a = adj.values[k][i][-1]
            ax = axes[row, col]
            im = ax.imshow(a, cmap="Blues")
            ax.set_title(f"sample {sid}: A_{k.upper()} at t0 (agent 0 = ego)", fontsize=9)
            ax.set_xlabel("agent")
            ax.set_ylabel("agent")
            fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    return fig


def strongest_partners(adj: AdjacencySet, position: int, top: int = 3) -> dict[str, list[int]]:
    """The ego's (agent 0) strongest partners at t0 under each kernel, as agent indices."""
    return {k: np.argsort(-v[position][-1][0])[:top].tolist() for k, v in adj.values.items()}
