"""Table 3 and Figs. 14-15 from closed-loop cells ``simulations/<warning>/p<pen>/seed<seed>/``.

Throughput per method and penetration (mean over seeds) and the improvement of LCEW over no
warning and over TTC as the mean of *paired* differences (same seed = same demand and
insertions) with a 95 % t interval; DRAC tail shares, collisions and teleports per method.

``none`` warns nobody, so its penetration does not matter: a ``none`` cell at the same
penetration is used when there is one, else the cell at penetration 0 pairs with every
penetration.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

METHODS = ("lcew", "none", "ttc")
DRAC_FIGURE_CAP = 5.0      # m/s^2: the x range of Fig. 14; the thresholds 2.4 and 3 lie inside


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


def _with_baseline(cells: pd.DataFrame) -> pd.DataFrame:
    """Cells per warned penetration, the ``none`` cells at penetration 0 copied into every
    penetration that has no ``none`` cell of its own."""
    warned = sorted(set(cells.loc[cells["warning"] != "none", "penetration"]))
    base = cells[(cells["warning"] == "none") & (cells["penetration"] == 0)]
    extra = [base.assign(penetration=p) for p in warned
             if not ((cells["warning"] == "none") & (cells["penetration"] == p)).any()]
    out = pd.concat([cells[cells["penetration"] > 0], *extra], ignore_index=True)
    return out if len(out) else cells


def _paired_by_seed(cells: pd.DataFrame, column: str):
    """Per penetration: (penetration, cells, the per-seed table of ``column`` by warning, and
    for each of none / TTC present beside LCEW the paired per-seed differences LCEW - other)."""
    for pen, g in _with_baseline(cells).groupby("penetration"):
        by = g.pivot_table(index="seed", columns="warning", values=column)
        diffs = {other: (by["lcew"] - by[other]).dropna() for other in ("none", "ttc")
                 if "lcew" in by and other in by}
        yield pen, g, by, diffs


def table3(cells: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for pen, g, by, diffs in _paired_by_seed(cells, "throughput"):
        row = {"penetration": pen, "seeds": int(len(by))}
        for m in METHODS:
            row[f"throughput_{m}"] = float(by[m].mean()) if m in by else np.nan
        for other, paired in diffs.items():
            mean, ci = _mean_ci(paired.to_numpy())
            rel = _mean_ci((paired / by[other].loc[paired.index] * 100).to_numpy())
            row.update({f"lcew_minus_{other}": mean, f"lcew_minus_{other}_ci95": ci,
                        f"lcew_vs_{other}_pct": rel[0], f"lcew_vs_{other}_pct_ci95": rel[1]})
        warned = g[g["warning"] != "none"]
        row["equipped_lc_share"] = float(warned["equipped_lc_share"].mean()) if len(warned) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def paired_safety(cells: pd.DataFrame, column: str) -> pd.DataFrame:
    """Paired differences (LCEW - other) of a per-cell measure over seeds, per penetration."""
    rows = []
    for pen, _, _, diffs in _paired_by_seed(cells, column):
        for other, paired in diffs.items():
            mean, ci = _mean_ci(paired.to_numpy())
            rows.append({"penetration": pen, "measure": column, "versus": other,
                         "lcew_minus_other": mean, "ci95": ci})
    return pd.DataFrame(rows)


def safety_table(cells: pd.DataFrame, vehicles: pd.DataFrame) -> pd.DataFrame:
    v = vehicles.groupby("warning").agg(lc_vehicles=("max_drac", "size"),
                                        drac_above_2_4=("max_drac", lambda x: float((x > 2.4).mean())),
                                        drac_above_3=("max_drac", lambda x: float((x > 3.0).mean())),
                                        max_jerk_median=("max_jerk", "median"),
                                        max_decel_median=("max_decel", "median"))
    c = cells.groupby("warning").agg(
        cells=("collisions", "size"), collisions=("collisions", "sum"), teleports=("teleports", "sum"),
        emergency_brakes=("emergency_brakes", "sum"), warnings=("warnings", "sum"))
    if "mean_speed_merge_area_mps" in cells:        # congested throughout the measured 15 min?
        c = c.join(cells.groupby("warning").agg(
            merge_speed_mps=("mean_speed_merge_area_mps", "mean"),
            max_minute_speed_mps=("max_minute_speed_merge_area_mps", "max"),
            density_veh_per_km_lane=("mean_density_merge_area_veh_per_km_lane", "mean")))
    if "wall_sumo_s" in cells:
        wall = cells["wall_sumo_s"] + cells["wall_warner_s"]
        c = c.join(cells.assign(wall=wall, ratio=wall / cells["wall_sumo_s"]).groupby("warning")
                   .agg(wall_s_mean=("wall", "mean"), wall_over_sumo=("ratio", "mean")))
    return v.join(c).reset_index()


def ssm_section(ssm_dir: Path, cells: pd.DataFrame) -> dict | None:
    """The SSM cross-check run (a no-warning cell rerun with SUMO's SSM device), with whether
    it reproduced the plain no-warning cell of its seed (the device is passive)."""
    f = Path(ssm_dir) / "summary.json"
    if not f.exists():
        return None
    s = json.loads(f.read_text())
    out = dict(s["ssm_check"])
    plain = cells[(cells["warning"] == "none") & (cells["seed"] == s["seed"])]
    if len(plain):
        out["same_throughput_as_plain_run"] = bool(plain["throughput"].iloc[0] == s["throughput"])
    out.update({"seed": s["seed"], "wall_s": s.get("wall_sumo_s", float("nan"))})
    return out


def distribution_figures(vehicles: pd.DataFrame) -> dict:
    """Fig. 14 (max DRAC) and Fig. 15 (max deceleration, max jerk) per method, over all cells."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def panel(ax, col, label, cap=None, log=False):
        # values beyond ``cap`` fall into the last bin (DRAC has a tail of near-zero gaps)
        hi = cap or float(np.nanpercentile(vehicles[col], 99.5)) or 1.0
        bins = np.linspace(0, hi, 31)
        for m in ("none", "ttc", "lcew"):
            x = vehicles.loc[vehicles["warning"] == m, col].dropna()
            if len(x):
                ax.hist(x.clip(upper=hi), bins=bins, histtype="step", density=True, lw=1.5,
                        label=f"{m} (n={len(x)})")
        ax.set_xlabel(label + (f", last bin: >= {hi:g}" if cap else ""))
        ax.set_ylabel("density")
        if log:
            ax.set_yscale("log")
        ax.legend()

    fig14, ax = plt.subplots(figsize=(6, 4))
    panel(ax, "max_drac", "max DRAC per LC vehicle [m/s²]", cap=DRAC_FIGURE_CAP, log=True)
    for thr in (2.4, 3.0):
        ax.axvline(thr, color="grey", ls=":", lw=1)
    ax.set_title("Fig. 14: max DRAC")
    fig14.tight_layout()
    fig15, axes = plt.subplots(1, 2, figsize=(11, 4))
    panel(axes[0], "max_decel", "max deceleration per LC vehicle [m/s²]")
    panel(axes[1], "max_jerk", "max jerk per LC vehicle [m/s³]")
    fig15.suptitle("Fig. 15: max deceleration and max jerk")
    fig15.tight_layout()
    return {"fig14_max_drac.png": fig14, "fig15_decel_jerk.png": fig15}
