"""Table 3 and Figs. 14-15 from closed-loop cells ``simulations/<warning>/p<pen>/seed<seed>/``.

Throughput per method and penetration (mean over seeds) and the improvement of LCEW over no
warning and over TTC as the mean of *paired* differences (same seed = same demand and
insertions) with a 95 % t interval; DRAC tail shares, collisions and teleports per method.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

METHODS = ("lcew", "none", "ttc")


def load_cells(root: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    summaries, vehicles = [], []
    for f in sorted(Path(root).glob("*/p*/seed*/summary.json")):
        s = json.loads(f.read_text())
        summaries.append({k: v for k, v in s.items() if not isinstance(v, dict)})
        pv = pd.read_parquet(f.parent / "per_vehicle.parquet")
        vehicles.append(pv.assign(warning=s["warning"], penetration=s["penetration"], seed=s["seed"]))
    if not summaries:
        raise FileNotFoundError(f"no closed-loop cells under {root}")
    return pd.DataFrame(summaries), pd.concat(vehicles, ignore_index=True)


def _mean_ci(x: np.ndarray) -> tuple[float, float]:
    from scipy import stats

    x = np.asarray(x, dtype=float)
    if len(x) < 2:
        return float(x.mean()) if len(x) else np.nan, np.nan
    return float(x.mean()), float(stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))


def table3(cells: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for pen, g in cells.groupby("penetration"):
        by = g.pivot_table(index="seed", columns="warning", values="throughput")
        row = {"penetration": pen, "seeds": int(len(by))}
        for m in METHODS:
            row[f"throughput_{m}"] = float(by[m].mean()) if m in by else np.nan
        for other in ("none", "ttc"):
            if "lcew" in by and other in by:
                paired = (by["lcew"] - by[other]).dropna()
                mean, ci = _mean_ci(paired.to_numpy())
                rel = _mean_ci((paired / by[other].loc[paired.index] * 100).to_numpy())
                row.update({f"lcew_minus_{other}": mean, f"lcew_minus_{other}_ci95": ci,
                            f"lcew_vs_{other}_pct": rel[0], f"lcew_vs_{other}_pct_ci95": rel[1]})
        row["equipped_lc_share"] = float(g["equipped_lc_share"].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def safety_table(cells: pd.DataFrame, vehicles: pd.DataFrame) -> pd.DataFrame:
    v = vehicles.groupby("warning").agg(lc_vehicles=("max_drac", "size"),
                                        drac_above_2_4=("max_drac", lambda x: float((x > 2.4).mean())),
                                        drac_above_3=("max_drac", lambda x: float((x > 3.0).mean())),
                                        max_jerk_median=("max_jerk", "median"),
                                        max_decel_median=("max_decel", "median"))
    c = cells.groupby("warning")[["collisions", "teleports", "emergency_brakes", "warnings"]].sum()
    return v.join(c).reset_index()


def distribution_figure(vehicles: pd.DataFrame):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, col, label in zip(axes, ("max_drac", "max_decel", "max_jerk"),
                              ("max DRAC [m/s²] (Fig. 14)", "max deceleration [m/s²] (Fig. 15a)",
                               "max jerk [m/s³] (Fig. 15b)")):
        hi = np.nanpercentile(vehicles[col], 99) or 1.0
        bins = np.linspace(0, hi, 30)
        for m in METHODS:
            x = vehicles.loc[vehicles["warning"] == m, col].dropna()
            if len(x):
                ax.hist(x.clip(upper=hi), bins=bins, histtype="step", density=True, lw=1.5, label=m)
        ax.set_xlabel(label)
        ax.legend()
    fig.tight_layout()
    return fig
