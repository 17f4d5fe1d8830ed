"""Table 2: prediction errors of every trained cell and of the kinematic baselines on the test
split (eq. 8-11), for all ROI vehicles and for the ego alone, with seeds pooled into a mean
and a 95 % interval (t distribution over seeds), and the verdicts of the paper's kernel claim:
paired differences STGCNN-MI minus each other row, seed by seed on the same test windows.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lcew.data.extraction import read_extraction_meta
from lcew.errors import ConfigError, DataError
from lcew.kernels.adjacency import MI_KERNELS, check_mi_settings
from lcew.kernels.precompute import read_mi_settings
from lcew.models.baselines import constant_acceleration, constant_velocity
from lcew.models.data import bucketed_batches, load_samples
from lcew.models.metrics import METRICS, accumulate, error_sums, finalize
from lcew.models.predictor import load_predictor

log = logging.getLogger(__name__)

BASELINES = {"cv": constant_velocity, "ca": constant_acceleration}
MODEL_LABELS = {
    "stgcnn_mi": "STGCNN-MI",
    "stgcnn_mi_disp": "STGCNN-MI (displacements)",
    "stgcnn_l": "STGCNN-L",
    "stgcnn": "STGCNN",
    "cv": "constant velocity",
    "ca": "constant acceleration",
}


def check_test_split(extracted_dir: Path) -> int:
    """The number of test samples; an empty test split is refused with what would fill it."""

    meta = read_extraction_meta(extracted_dir)
    samples = pd.read_parquet(Path(extracted_dir) / "samples.parquet", columns=["event_id", "split"])
    n_test = int((samples["split"] == "test").sum())
    if n_test == 0:
        raise DataError(
            f"the test split is empty: {samples['event_id'].nunique()} LC event(s) with samples, "
            f"of which samples.test_share={meta.test_share:g} makes none test. For data that is "
            "only for evaluation, extract it with samples.test_share=1 (every sample is test)",
            file=str(Path(extracted_dir) / "samples.parquet"),
            field="samples.test_share",
        )
    return n_test


def applicable_cells(
    cells: pd.DataFrame, extracted_dir: Path, adjacency_file: Path | None = None
) -> pd.DataFrame:
    """The cells that can run on an extraction (e.g. SUMO-trained models on a case set):
    horizons up to its future length (longer ones are left out, logged); a model observing
    another number of frames than the samples hold, or trained on MI computed otherwise than
    ``adjacency_file``'s, is refused, naming both."""

    meta = read_extraction_meta(extracted_dir)
    data_mi = read_mi_settings(adjacency_file) if adjacency_file is not None else None
    too_long = cells["horizon"] > meta.future_frames
    if too_long.any():
        log.info(
            "left out: horizons %s (the samples of %s have %d future frames)",
            sorted(set(cells.loc[too_long, "horizon"])),
            extracted_dir,
            meta.future_frames,
        )
    cells = cells[~too_long]
    if cells.empty:
        raise ConfigError(
            "models_dir", f"no trained horizon fits the {meta.future_frames} future frames of {extracted_dir}"
        )
    for cell in cells.itertuples():
        hparams = torch.load(cell.checkpoint, map_location="cpu", weights_only=True)["hyper_parameters"]
        obs = int(hparams["obs_frames"])
        if hparams.get("kernel") in MI_KERNELS:
            check_mi_settings(
                hparams.get("mi_settings"), data_mi, str(cell.checkpoint), f"the adjacency {adjacency_file}"
            )
        if obs != meta.obs_frames:
            raise ConfigError(
                "models_dir",
                f"{cell.checkpoint} observes {obs} frames, the samples of {extracted_dir} hold "
                f"{meta.obs_frames} (samples.obs_frames): train models with the same history length",
            )
    return cells.reset_index(drop=True)


def _errors(predict, batches) -> dict[str, dict[str, float]]:
    """All-vehicle and ego-only errors of ``predict(batch) -> (B, 2, F, N)`` over batches."""
    all_sums, ego_sums = None, None
    with torch.no_grad():
        for b in batches:
            pred = predict(b)
            all_sums = accumulate(all_sums, error_sums(pred, b["y"], b["mask"]))
            ego = torch.zeros_like(b["mask"])
            ego[:, 0] = True  # agent 0 is the ego
            ego_sums = accumulate(ego_sums, error_sums(pred, b["y"], ego))
    return {"all": finalize(all_sums), "ego": finalize(ego_sums)}


def evaluate_cells(
    cells: pd.DataFrame, extracted_dir: Path, adjacency_file: Path, batch_size: int = 32
) -> pd.DataFrame:
    """Long table: model, horizon, seed, vehicles (all/ego), metric, value."""
    rows = []
    cache: dict[tuple[str, int], list] = {}
    for cell in cells.itertuples():
        model = load_predictor(cell.checkpoint)
        kernel = model.hparams.kernel
        key = (kernel, cell.horizon)
        if key not in cache:
            sets = load_samples(extracted_dir, adjacency_file, kernel, cell.horizon, splits=("test",))
            cache[key] = bucketed_batches(sets["test"], batch_size, seed=0)
        errs = _errors(lambda b, model=model: model(b["x"], b["a"], b["mask"]), cache[key])
        for who, values in errs.items():
            for metric, v in values.items():
                rows.append((cell.model, cell.horizon, cell.seed, who, metric, v))
    # baselines on the same windows (any kernel's batches: inputs are identical)
    for horizon in sorted(cells["horizon"].unique()):
        batches = next(v for (k, h), v in cache.items() if h == horizon)
        for name, fn in BASELINES.items():
            errs = _errors(
                lambda b, fn=fn, horizon=int(horizon): fn(b["x"], horizon) * b["mask"][:, None, None, :],
                batches,
            )
            for who, values in errs.items():
                for metric, v in values.items():
                    rows.append((name, int(horizon), 0, who, metric, v))
    return pd.DataFrame(rows, columns=["model", "horizon", "seed", "vehicles", "metric", "value"])


def table2(long: pd.DataFrame) -> pd.DataFrame:
    """Mean over seeds with a 95 % t interval (half-width; NaN with one seed)."""
    from scipy import stats

    g = long.groupby(["vehicles", "metric", "horizon", "model"])["value"]
    out = g.agg(["mean", "std", "count"]).reset_index()
    tq = stats.t.ppf(0.975, np.maximum(out["count"] - 1, 1))
    out["ci95"] = np.where(out["count"] > 1, tq * out["std"] / np.sqrt(out["count"]), np.nan)
    return out.drop(columns="std").rename(columns={"count": "seeds"})


#: the comparisons of the verdict table: (model, reference); rows whose models are missing
#: are left out. MI on displacements is also compared with MI on positions (the ablation).
VERDICT_PAIRS = (
    ("stgcnn_mi", "stgcnn"),
    ("stgcnn_mi", "stgcnn_l"),
    ("stgcnn_mi", "cv"),
    ("stgcnn_mi_disp", "stgcnn"),
    ("stgcnn_mi_disp", "stgcnn_l"),
    ("stgcnn_mi_disp", "cv"),
    ("stgcnn_mi_disp", "stgcnn_mi"),
)
DETERMINISTIC = tuple(BASELINES)  # no training seed: one value serves every seed


def paired_verdicts(long: pd.DataFrame, level: float = 0.95) -> pd.DataFrame:
    """Per vehicles, metric, horizon and comparison: the mean of the per-seed differences
    ``model - reference`` (same seed, same test windows; a kinematic baseline has one value
    for all seeds), its t interval over the seeds, and a verdict: "better" (the interval lies
    below 0: lower error), "worse" (above 0) or "undecided" (it contains 0, or one seed)."""
    from scipy import stats

    rows = []
    for (vehicles, metric, horizon), g in long.groupby(["vehicles", "metric", "horizon"]):
        by_model = {m: gm.set_index("seed")["value"] for m, gm in g.groupby("model")}
        for model, ref in VERDICT_PAIRS:
            if model not in by_model or ref not in by_model:
                continue
            a = by_model[model]
            b = by_model[ref]
            if ref in DETERMINISTIC:
                b = pd.Series(float(b.iloc[0]), index=a.index)
            seeds = a.index.intersection(b.index)
            d = (a.loc[seeds] - b.loc[seeds]).to_numpy(dtype=float)
            n = len(d)
            mean = float(d.mean()) if n else np.nan
            if n > 1:
                half = float(stats.t.ppf(0.5 + level / 2, n - 1) * d.std(ddof=1) / np.sqrt(n))
                lo, hi = mean - half, mean + half
            else:
                lo = hi = np.nan
            if n > 1 and hi < 0:
                verdict = "better"
            elif n > 1 and lo > 0:
                verdict = "worse"
            else:
                verdict = "undecided" if n > 1 else "undecided (one seed)"
            rows.append(
                {
                    "vehicles": vehicles,
                    "metric": metric,
                    "horizon": int(horizon),
                    "model": model,
                    "reference": ref,
                    "seeds": n,
                    "difference": mean,
                    "ci_low": lo,
                    "ci_high": hi,
                    "verdict": verdict,
                }
            )
    return pd.DataFrame(
        rows,
        columns=[
            "vehicles",
            "metric",
            "horizon",
            "model",
            "reference",
            "seeds",
            "difference",
            "ci_low",
            "ci_high",
            "verdict",
        ],
    )


def markdown_verdicts(verdicts: pd.DataFrame, vehicles: str = "all") -> str:
    """One row per comparison and metric, one column per horizon: difference [interval] verdict."""
    v = verdicts[verdicts["vehicles"] == vehicles]
    if v.empty:
        return "(no comparison: a model of the pair was not trained)\n"
    horizons = sorted(v["horizon"].unique())
    lines = [
        "| comparison | metric | " + " | ".join(f"h = {h}" for h in horizons) + " |",
        "|" + "---|" * (len(horizons) + 2),
    ]
    for (model, ref, metric), g in v.groupby(["model", "reference", "metric"], sort=False):
        cells = []
        for h in horizons:
            r = g[g["horizon"] == h]
            if r.empty:
                cells.append("")
                continue
            r = r.iloc[0]
            ci = "" if np.isnan(r["ci_low"]) else f" [{r['ci_low']:+.3f}, {r['ci_high']:+.3f}]"
            cells.append(f"{r['difference']:+.3f}{ci} {r['verdict']}")
        label = f"{MODEL_LABELS.get(model, model)} − {MODEL_LABELS.get(ref, ref)}"
        lines.append(f"| {label} | {metric.upper()} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_table2(t2: pd.DataFrame, vehicles: str = "all") -> str:
    t = t2[t2["vehicles"] == vehicles].copy()

    def cell(r):
        return f"{r['mean']:.2f}" + ("" if np.isnan(r["ci95"]) else f" ± {r['ci95']:.2f}")

    t["cell"] = t.apply(cell, axis=1)
    wide = t.pivot_table(index=["metric", "horizon"], columns="model", values="cell", aggfunc="first")
    order = [
        m for m in ("stgcnn_mi", "stgcnn_mi_disp", "stgcnn_l", "stgcnn", "cv", "ca") if m in wide.columns
    ]
    wide = wide[order].reindex([m for m in METRICS if m in wide.index.get_level_values(0)], level=0)
    means = t.pivot_table(index=["metric", "horizon"], columns="model", values="mean")[order]
    header = "| metric | horizon | " + " | ".join(MODEL_LABELS.get(m, m) for m in order) + " |"
    lines = [header, "|" + "---|" * (len(order) + 2)]
    for (metric, horizon), row in wide.iterrows():
        best = means.loc[(metric, horizon)].idxmin()
        cells = [f"**{row[m]}**" if m == best else row[m] for m in order]
        lines.append(f"| {metric.upper()} | {horizon} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def prediction_figure(
    cells: pd.DataFrame,
    extracted_dir: Path,
    adjacency_file: Path,
    model_name: str,
    horizon: int,
    n_samples: int = 2,
    seed: int = 0,
):
    """Fig. 8a/9a-style: history, truth and prediction per vehicle for chosen test samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cell = cells[(cells["model"] == model_name) & (cells["horizon"] == horizon)].iloc[0]
    model = load_predictor(cell.checkpoint)
    sets = load_samples(extracted_dir, adjacency_file, model.hparams.kernel, horizon, splits=("test",))
    test = sets["test"]
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(test.n_agents), size=min(n_samples, len(test.n_agents)), replace=False)
    fig, axes = plt.subplots(len(picks), 1, figsize=(10, 3.2 * len(picks)), squeeze=False)
    for ax, i in zip(axes[:, 0], picks):
        b = bucketed_batches(
            type(test)(
                test.sample_id[[i]],
                test.n_agents[[i]],
                [test.obs[i]],
                [test.fut[i]],
                [test.adj[i]],
                [test.origin[i]],
            ),
            1,
            0,
        )[0]
        with torch.no_grad():
            pred = model(b["x"], b["a"], b["mask"])[0].numpy()  # (2, F, N)
        origin = test.origin[i]
        for v in range(test.n_agents[i]):
            color = "k" if v == 0 else f"C{v % 10}"
            hist = test.obs[i][v] + origin[v]
            truth = test.fut[i][v] + origin[v]
            ax.plot(hist[:, 0], hist[:, 1], "-", color=color, lw=2 if v == 0 else 1)
            ax.plot(truth[:, 0], truth[:, 1], "--", color=color, lw=1)
            ax.plot(pred[0, :, v] + origin[v, 0], pred[1, :, v] + origin[v, 1], ":", color=color, lw=1.5)
        ax.set_title(
            f"{MODEL_LABELS.get(model_name, model_name)}, test sample {test.sample_id[i]}, "
            f"{test.n_agents[i]} vehicles (black: ego; solid history, dashed truth, "
            "dotted prediction)",
            fontsize=9,
        )
        ax.set_xlabel("s [m]")
        ax.set_ylabel("d [m]")
    fig.tight_layout()
    return fig
