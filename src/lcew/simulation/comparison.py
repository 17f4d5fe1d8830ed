"""Table 3 and Figs. 14-15 from closed-loop cells ``simulations/<warning>/p<pen>/seed<seed>/``.

Methods are compared on **paired seeds**: a seed fixes the demand and the insertions (checked:
the insertion list — id, depart time, lane, speed factor — must be identical under every
method of a seed) and which vehicles are equipped at each penetration. Every comparison is the
mean of per-seed differences with a 95 % t interval, and for throughput also the minimum
detectable difference (two-sided 5 %, power 80 %) at the seeds used.

* ``none`` warns nobody; it runs at each penetration's demand (``penetration_as: lc_demand``,
  the LC share rises with the penetration) and pairs with the methods of that penetration and
  seed. Under ``equipped_share`` the demand is one for all penetrations: a single no-warning
  cell of the seed (any penetration) pairs with every penetration.
* comparisons: LCEW - none, LCEW - TTC, LCEW - placebo, LCEW - CV, TTC - placebo, CV - none,
  placebo - none (the placebo warns at LCEW's rate: LCEW - placebo is what the warning *says*,
  placebo - none what reacting *does*; CV is LCEW's conflict rule on constant-velocity
  predictions: LCEW - CV is what the learned predictor adds).
* **primary population** (safety): fixed before treatment from the demand alone — the
  equipped vehicles (at that penetration) of the ego kinds whose *scheduled* departure lies in
  the measured period (less a margin to reach the segment): the same ids under every method of
  a seed, measured over their whole time on the segment in each method's run, paired by id.
  The **LC subgroup** is symmetric: those of them that changed lane in *any* method's run of the
  seed and penetration. The secondary table's "all LC vehicles of each run" selects on an
  outcome and is kept only as a description. (Cells written before the schedule carried the
  equipment draw fall back to the earlier rule: equipped vehicles that changed lane in the
  no-warning run.)
* **endpoints** fixed in conf/table3.yaml before the run: one primary safety and one primary
  efficiency endpoint per penetration for the primary comparison; every other measure and
  comparison is secondary; Holm within each family (:mod:`lcew.simulation.inference`).
* per-cell counts (collisions, teleports, emergency brakes, warned ego-steps, reactions,
  time under the shortened response time) as per-cell means with intervals, per penetration.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lcew.errors import ConfigError, DataError
from lcew.simulation.inference import (
    claim_test,
    claim_verdict,
    cluster_bootstrap,
    holm,
    mean_ci,
    min_detectable,
    paired_seed_test,
    seeds_for_power,
    verdict,
)
from lcew.simulation.metrics import threshold_key

METHODS = ("none", "placebo", "ttc", "cv", "lcew")
COMPARISONS = (
    ("lcew", "none"),
    ("lcew", "ttc"),
    ("lcew", "placebo"),
    ("lcew", "cv"),  # does the learned predictor add anything over constant velocity?
    ("ttc", "placebo"),
    ("cv", "none"),
    ("placebo", "none"),
)
#: m/s^2: Fig. 14's x range (the thresholds lie inside) and the max_drac outcome's cap
DRAC_CAP = 5.0
COUNTS = (
    "collisions",
    "teleports",
    "longest_standstill_s",
    "emergency_brakes",
    "ego_steps",
    "ego_steps_warned",
    "reactions",
    "deferrals",
    "short_type_vehicle_s",
    "reaction_delays_brake",
    "reaction_delays_cut_in",
    "reaction_delays_warned",
    "reaction_delays_released",
    "warning_episodes",
    "warning_episodes_per_warned_ego",
    "ego_conflicts",
    "ego_conflicts_warned_share",
    "warning_lead_s_median",
    "dose_ratio_reactions",  # placebo / LCEW of the same penetration and seed (1: matched)
    "dose_ratio_short_type_vehicle_s",
    "placebo_carried_episodes",
    "placebo_undelivered_episodes",
)
#: the dose table's measures, and those a placebo cell must match (issue 26: its reactions and
#: warned seconds within DOSE_TOLERANCE of LCEW's cell; episodes are reported beside them: an
#: LC process that pauses mid-episode splits it in two)
DOSE_MEASURES = ("warning_episodes", "reactions", "short_type_vehicle_s")
DOSE_MATCHED_ON = ("reactions", "short_type_vehicle_s")
DOSE_TOLERANCE = 0.10


def load_cells(root: Path) -> tuple[pd.DataFrame, dict, dict]:
    """Cell summaries, and per cell (warning, penetration, seed) its vehicles and insertions."""
    summaries, vehicles, insertions = [], {}, {}
    for f in sorted(Path(root).glob("*/p*/seed*/summary.json")):
        s = json.loads(f.read_text())
        summaries.append({k: v for k, v in s.items() if not isinstance(v, dict)})
        key = (s["warning"], float(s["penetration"]), int(s["seed"]))
        every = f.parent / "all_vehicles.parquet"
        vehicles[key] = pd.read_parquet(every if every.exists() else f.parent / "per_vehicle.parquet")
        ins = f.parent / "insertions.parquet"
        if ins.exists():
            insertions[key] = pd.read_parquet(ins)
    if not summaries:
        raise DataError("no closed-loop cells (run `dvc repro simulate_none` first)", file=str(root))
    cells = pd.DataFrame(summaries)
    for c in COUNTS:  # undefined shares and medians are JSON null: NaN here
        if c in cells:
            cells[c] = pd.to_numeric(cells[c])
    return cells, vehicles, insertions


PAIRING_COLUMNS = ["vehicle", "depart_s", "edge", "lane", "speed_factor"]
#: the drivers' gap acceptance and demand roles (cells written before them lack the columns)
PAIRING_COLUMNS_IF_PRESENT = ["lc_assertive", "role", "lc_at_m", "equip_draw"]


def _reference(cells: list, pen: float):
    """The no-warning cell a cell of ``pen`` pairs with: the one at ``pen``, else any of the
    seed (one demand for all penetrations), else the seed's first cell."""
    nones = [(k, v) for k, v in cells if k[0] == "none"]
    return next(((k, v) for k, v in nones if k[1] == pen), nones[0] if nones else cells[0])


def check_pairing(insertions: dict) -> dict:
    """Every method's insertion list of a seed and penetration (vehicle, scheduled departure,
    edge, lane, speed factor, gap acceptance, role) equals that of the no-warning run it pairs
    with; else a DataError naming the seed, the cell and the first vehicle that differs. Also
    measures how often the *actual* insertion time differed from the no-warning run's (a full
    entry lane delays it: an outcome, reported)."""
    by_seed: dict[int, list] = {}
    for key, ins in insertions.items():
        by_seed.setdefault(key[2], []).append((key, ins.sort_values("vehicle", ignore_index=True)))
    delayed, compared = 0, 0
    for seed, cells in by_seed.items():
        for key, ins in cells:
            ref_key, ref = _reference(cells, key[1])
            columns = PAIRING_COLUMNS + [c for c in PAIRING_COLUMNS_IF_PRESENT if c in ins and c in ref]
            if not ins[columns].equals(ref[columns]):
                m = ins.merge(ref, on="vehicle", how="outer", suffixes=("", "_ref"), indicator=True)
                differs = m["_merge"] != "both"
                for c in columns[1:]:
                    differs |= (m[c] != m[f"{c}_ref"]) & ~(m[c].isna() & m[f"{c}_ref"].isna())
                bad = m[differs].iloc[0]
                raise DataError(
                    f"seed {seed}: the insertions of {key[0]} p{key[1]} differ from "
                    f"{ref_key[0]} p{ref_key[1]} (first: vehicle {bad['vehicle']}); "
                    "the cells are not paired",
                    field="insertions",
                )
            if key != ref_key and "inserted_s" in ins:
                both = ins["inserted_s"].notna() & ref["inserted_s"].notna()
                delayed += int((ins.loc[both, "inserted_s"] != ref.loc[both, "inserted_s"]).sum())
                compared += int(both.sum())
    return {
        "seeds_checked": len(by_seed),
        "cells_checked": len(insertions),
        "actual_insertion_time_differs_share": delayed / compared if compared else 0.0,
    }


def _per_penetration(cells: pd.DataFrame):
    """(penetration, cells of that penetration with the seed's no-warning cell added)."""
    nones = cells[cells["warning"] == "none"]
    for pen in sorted(set(cells.loc[cells["warning"] != "none", "penetration"])):
        g = cells[(cells["penetration"] == pen) & (cells["warning"] != "none")]
        base = nones[nones["penetration"] == pen]
        if base.empty:  # one demand for every penetration (equipped_share): any of the seed's
            base = nones.drop_duplicates("seed")
        yield pen, pd.concat([g, base.assign(penetration=pen)], ignore_index=True)


def _paired(by: pd.DataFrame) -> dict:
    """``by``: seeds x methods of one measure -> per comparison the per-seed differences."""
    return {(a, b): (by[a] - by[b]).dropna() for a, b in COMPARISONS if a in by and b in by}


def table3(cells: pd.DataFrame) -> pd.DataFrame:
    """Throughput per method and penetration, and the paired comparisons."""
    rows = []
    for pen, g in _per_penetration(cells):
        by = g.pivot_table(index="seed", columns="warning", values="throughput")
        row = {"penetration": pen, "seeds": int(by.dropna().shape[0])}
        for m in METHODS:
            row[f"throughput_{m}"] = float(by[m].mean()) if m in by else np.nan
        for (a, b), d in _paired(by).items():
            mean, ci = mean_ci(d)
            row.update(
                {f"{a}_minus_{b}": mean, f"{a}_minus_{b}_ci95": ci, f"{a}_minus_{b}_mde": min_detectable(d)}
            )
        warned = g[g["warning"] != "none"]
        row["equipped_lc_share"] = float(warned["equipped_lc_share"].mean()) if len(warned) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


#: DRAC levels whose exceedance shares Table 3 reports (conf/table3.yaml drac_thresholds)
DRAC_THRESHOLDS = (2.4, 3.0)


def safety_measures(drac_thresholds=DRAC_THRESHOLDS) -> dict:
    """Per-population safety measures: medians of the per-vehicle max DRAC (both roles), the
    shares above each DRAC threshold, mean max deceleration and jerk."""
    # the tail shares are the paper's measures, but with a few to 17 primary vehicles per
    # seed and a tail of ~0.5 % they are 0 for nearly every cell: the medians of the
    # per-vehicle max DRAC are what can show a difference between methods at all
    measures = {
        "drac_follower_median": lambda v: v["max_drac"].median(),
        "drac_leader_median": lambda v: v["max_drac_as_leader"].median(),
    }
    for role, col in (("follower", "max_drac"), ("leader", "max_drac_as_leader")):
        for thr in drac_thresholds:
            measures[f"drac_{role}_above_{threshold_key(thr)}"] = lambda v, col=col, thr=thr: (
                v[col] > thr
            ).mean()
    measures["max_decel_mean"] = lambda v: v["max_decel"].mean()
    measures["max_jerk_mean"] = lambda v: v["max_jerk"].mean()
    return measures


SAFETY_MEASURES = safety_measures()


def _cell_vehicles(vehicles: dict, warning: str, pen: float, seed: int) -> pd.DataFrame | None:
    """The vehicles of a cell; for no warning the seed's cell at ``pen``, else at any
    penetration (one demand for all of them: equipped_share)."""
    if warning != "none" or ("none", pen, seed) in vehicles:
        return vehicles.get((warning, pen, seed))
    keys = sorted(k for k in vehicles if k[0] == "none" and k[2] == seed)
    return vehicles[keys[0]] if keys else None


@dataclass(frozen=True)
class PopulationRule:
    """Who Table 3's primary population is: the equipped vehicles of ``ego_kinds`` whose
    scheduled departure lies in ``window``, read from the cells' ``insertions`` (without them,
    or for cells written before the schedule carried the equipment draw, the earlier rule)."""

    ego_kinds: tuple[str, ...] = ("mainline",)
    insertions: dict | None = None
    window: tuple[float, float] | None = None


def primary_population(
    vehicles: dict, seed: int, pen: float, rule: PopulationRule = PopulationRule()
) -> np.ndarray:
    """The equipped vehicles (at ``pen``) of the rule's ego kinds whose scheduled departure lies
    in its window (from the seed's insertion schedule: the same ids under every method);
    without a schedule that carries the equipment draw, the earlier rule: equipped vehicles
    that change lane in the seed's no-warning run."""
    ego_kinds, window = rule.ego_kinds, rule.window
    sched = _cell_schedule(rule.insertions or {}, pen, seed)
    if sched is not None and "equip_draw" in sched and window is not None:
        origin = np.where(sched["vehicle"].str.split(".").str[0] == "ramp", "ramp", "mainline")
        sel = (
            (sched["equip_draw"] < pen)
            & pd.Series(origin, index=sched.index).isin(ego_kinds)
            & sched["depart_s"].between(window[0], window[1], inclusive="left")
        )
        return sched.loc[sel, "vehicle"].to_numpy()
    base = _cell_vehicles(vehicles, "none", pen, seed)
    if base is None or "equip_draw" not in base:
        return np.array([], dtype=object)
    sel = base["lc"] & (base["equip_draw"] < pen) & base["origin"].isin(ego_kinds)
    return base.loc[sel, "vehicle"].to_numpy()


def _cell_schedule(insertions: dict, pen: float, seed: int) -> pd.DataFrame | None:
    """The insertion schedule of a seed and penetration (identical in every arm: checked)."""
    keys = sorted(k for k in insertions if k[1] == pen and k[2] == seed) or sorted(
        k for k in insertions if k[0] == "none" and k[2] == seed
    )
    return insertions[keys[0]] if keys else None


def population_window(cells: pd.DataFrame, margin_s: float) -> tuple[float, float] | None:
    """Scheduled departures that count: the measured period less ``margin_s`` at its end
    (time to reach the segment); None for cells that did not record their period."""
    if not {"measured_from_s", "measured_min"} <= set(cells.columns):
        return None
    start = cells["measured_from_s"].dropna()
    if start.empty:
        return None
    t0 = float(start.iloc[0])
    return t0, t0 + 60.0 * float(cells["measured_min"].dropna().iloc[0]) - margin_s


def safety_tables(
    cells: pd.DataFrame,
    vehicles: dict,
    rule: PopulationRule = PopulationRule(),
    drac_thresholds=DRAC_THRESHOLDS,
):
    """(primary: paired differences over the fixed population, secondary: all LC vehicles of
    each run, per method and penetration)."""
    measures = safety_measures(drac_thresholds)
    primary, secondary = [], []
    for pen, g in _per_penetration(cells):
        per_seed = []
        for r in g.itertuples():
            v = _cell_vehicles(vehicles, r.warning, pen, int(r.seed))
            pop = primary_population(vehicles, int(r.seed), pen, rule)
            fixed = v[v["vehicle"].isin(pop)]
            lc = v[v["lc"]] if "lc" in v else v
            per_seed.append(
                {
                    "seed": int(r.seed),
                    "warning": r.warning,
                    "population": len(fixed),
                    **{f"p_{k}": f(fixed) if len(fixed) else np.nan for k, f in measures.items()},
                    **{f"s_{k}": f(lc) if len(lc) else np.nan for k, f in measures.items()},
                }
            )
        t = pd.DataFrame(per_seed)
        for k in measures:
            by = t.pivot_table(index="seed", columns="warning", values=f"p_{k}")
            for (a, b), d in _paired(by).items():
                mean, ci = mean_ci(d)
                primary.append(
                    {
                        "penetration": pen,
                        "measure": k,
                        "comparison": f"{a} - {b}",
                        "seeds": len(d),
                        "difference": mean,
                        "ci95": ci,
                    }
                )
        pop = t[t["warning"] == "none"]["population"]
        for m, tm in t.groupby("warning"):
            row = {
                "penetration": pen,
                "warning": m,
                "cells": len(tm),
                "primary_population_mean": float(pop.mean()) if len(pop) else np.nan,
            }
            for k in measures:
                row[f"primary_{k}"], row[f"primary_{k}_ci95"] = mean_ci(tm[f"p_{k}"])
                row[f"secondary_{k}"], row[f"secondary_{k}_ci95"] = mean_ci(tm[f"s_{k}"])
            secondary.append(row)
    # no paired seed with a primary population (e.g. one short cell whose equipped vehicles all
    # departed before the measured period): the table's columns without rows, not a headless CSV
    columns = ["penetration", "measure", "comparison", "seeds", "difference", "ci95"]
    return pd.DataFrame(primary, columns=columns), pd.DataFrame(secondary)


def tail_samples(cells: pd.DataFrame, vehicles: dict, rule: PopulationRule) -> dict:
    """Per (warning, penetration) and seed: the max DRAC of either role of each vehicle of the
    primary population that the run measured (the values the peaks-over-threshold fit pools)."""
    out: dict = {}
    for pen, g in _per_penetration(cells):
        for r in g.itertuples():
            v = _cell_vehicles(vehicles, r.warning, pen, int(r.seed))
            if v is None:
                continue
            fixed = v[v["vehicle"].isin(primary_population(vehicles, int(r.seed), pen, rule))]
            values = np.maximum(
                fixed["max_drac"].to_numpy(float), fixed["max_drac_as_leader"].to_numpy(float)
            )
            out.setdefault((r.warning, pen), {})[int(r.seed)] = values
    return out


def count_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per method and penetration: per-cell means of the counts, with 95 % intervals."""
    rows = []
    for pen, g in _per_penetration(cells):
        for m, gm in g.groupby("warning"):
            row = {"penetration": pen, "warning": m, "cells": len(gm)}
            for c in COUNTS:
                if c in gm:
                    row[c], row[f"{c}_ci95"] = mean_ci(gm[c])
            if {"ego_steps", "ego_steps_warned"} <= set(gm):
                rate = gm["ego_steps_warned"] / gm["ego_steps"].where(gm["ego_steps"] > 0)
                row["warn_rate_per_ego_step"], row["warn_rate_per_ego_step_ci95"] = mean_ci(rate)
            if "mean_speed_merge_area_mps" in gm:  # congested throughout the 15 min?
                row["merge_speed_mps"] = float(gm["mean_speed_merge_area_mps"].mean())
                row["max_minute_speed_mps"] = float(gm["max_minute_speed_merge_area_mps"].max())
            if "wall_sumo_s" in gm:
                row["wall_s_mean"] = float((gm["wall_sumo_s"] + gm["wall_warner_s"]).mean())
            rows.append(row)
    return pd.DataFrame(rows)


def dose_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per penetration and seed: the placebo's dose next to LCEW's (episodes, reactions,
    vehicle-seconds under the warned reaction time), their ratios, the episodes the placebo
    carried over (each hand-over counted) or never gave, and whether the ratios of
    DOSE_MATCHED_ON lie within DOSE_TOLERANCE of 1."""
    both = cells[cells["warning"].isin(["lcew", "placebo"])]
    rows = []
    for (pen, seed), g in both.groupby(["penetration", "seed"]):
        by = {w: r for w, r in zip(g["warning"], g.to_dict("records"))}
        if set(by) != {"lcew", "placebo"}:
            continue
        row = {"penetration": pen, "seed": seed}
        for m in DOSE_MEASURES:
            lcew, placebo = float(by["lcew"].get(m, np.nan)), float(by["placebo"].get(m, np.nan))
            row[f"{m}_lcew"], row[f"{m}_placebo"] = lcew, placebo
            row[f"{m}_ratio"] = placebo / lcew if lcew > 0 else np.nan
        for k in ("placebo_carried_episodes", "placebo_undelivered_episodes"):
            row[k] = by["placebo"].get(k, np.nan)
        ratios = np.array([row[f"{m}_ratio"] for m in DOSE_MATCHED_ON])
        row["matched"] = bool(np.isfinite(ratios).all() and (np.abs(ratios - 1) <= DOSE_TOLERANCE).all())
        rows.append(row)
    return pd.DataFrame(rows)


def ssm_section(ssm_dir: Path, cells: pd.DataFrame) -> dict | None:
    """The SSM cross-check run (a no-warning cell rerun with SUMO's SSM device), with whether
    it reproduced the plain no-warning cell of its seed (the device is passive)."""
    f = Path(ssm_dir) / "summary.json"
    if not f.exists():
        return None
    s = json.loads(f.read_text())
    out = dict(s["ssm_check"])
    plain = cells[(cells["warning"] == "none") & (cells["seed"] == s["seed"])]
    if (plain["penetration"] == float(s["penetration"])).any():
        plain = plain[plain["penetration"] == float(s["penetration"])]
    if len(plain):
        out["same_throughput_as_plain_run"] = bool(plain["throughput"].iloc[0] == s["throughput"])
    out.update({"seed": s["seed"], "wall_s": s.get("wall_sumo_s", float("nan"))})
    return out


def distribution_figures(
    cells: pd.DataFrame,
    vehicles: dict,
    rule: PopulationRule = PopulationRule(),
    drac_thresholds=DRAC_THRESHOLDS,
) -> dict:
    """Fig. 14 (max DRAC, both roles) and Fig. 15 (max deceleration, max jerk) per method over
    the primary population of every (seed, penetration)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parts = []
    for pen, g in _per_penetration(cells):
        for r in g.itertuples():
            v = _cell_vehicles(vehicles, r.warning, pen, int(r.seed))
            pop = primary_population(vehicles, int(r.seed), pen, rule)
            parts.append(v[v["vehicle"].isin(pop)].assign(warning=r.warning))
    pool = (
        pd.concat(parts, ignore_index=True)
        if parts
        else pd.DataFrame(columns=["warning", "max_drac", "max_drac_as_leader", "max_decel", "max_jerk"])
    )

    def panel(ax, col, label, cap=None, log=False):
        # values beyond ``cap`` fall into the last bin (DRAC has a tail of near-zero gaps)
        hi = cap or (float(np.nanpercentile(pool[col], 99.5)) if len(pool) else 1.0) or 1.0
        bins = np.linspace(0, hi, 31)
        for m in METHODS:
            x = pool.loc[pool["warning"] == m, col].dropna()
            if len(x):
                ax.hist(
                    x.clip(upper=hi),
                    bins=bins,
                    histtype="step",
                    density=True,
                    lw=1.5,
                    label=f"{m} (n={len(x)})",
                )
        ax.set_xlabel(label + (f", last bin: >= {hi:g}" if cap else ""))
        ax.set_ylabel("density")
        if log:
            ax.set_yscale("log")
        ax.legend(fontsize=7)

    fig14, axes = plt.subplots(1, 2, figsize=(11, 4))
    panel(axes[0], "max_drac", "max DRAC as follower [m/s²]", cap=DRAC_CAP, log=True)
    panel(axes[1], "max_drac_as_leader", "max DRAC of its follower [m/s²]", cap=DRAC_CAP, log=True)
    for ax in axes:
        for thr in drac_thresholds:
            ax.axvline(thr, color="grey", ls=":", lw=1)
    fig14.suptitle("Fig. 14: max DRAC, primary population (equipped vehicles fixed by the demand)")
    fig14.tight_layout()
    fig15, axes = plt.subplots(1, 2, figsize=(11, 4))
    panel(axes[0], "max_decel", "max deceleration [m/s²]")
    panel(axes[1], "max_jerk", "max jerk [m/s³]")
    fig15.suptitle("Fig. 15: max deceleration and max jerk, primary population")
    fig15.tight_layout()
    return {"fig14_max_drac.png": fig14, "fig15_decel_jerk.png": fig15}


# ----------------------------------------------------------------------------- endpoints

#: per-cell outcomes (one value per run): throughput, and harm = emergency brakes + collisions
CELL_OUTCOMES = ("throughput", "harm_events", "hard_brakes")
#: the populations an outcome per vehicle is reported over
POPULATIONS = ("population", "lc_subgroup")


def vehicle_outcomes(ttc_levels=(1.5,), drac_thresholds=DRAC_THRESHOLDS, pet_levels=(1.0,)) -> dict:
    """Per-vehicle outcomes of the endpoint tables; a run's value is their mean over the
    population's vehicles it measured (a share is the mean of 0 / 1). Vehicles of cells
    written before a column existed give NaN, not 0."""

    def min_ttc(v):
        if "min_ttc" not in v:
            return pd.Series(np.nan, index=v.index)
        return np.minimum(v["min_ttc"], v["min_ttc_as_leader"])

    out = {
        f"ttc_below_{threshold_key(level)}": lambda v, level=level: (
            (min_ttc(v) < level).where(min_ttc(v).notna()).astype(float)
        )
        for level in ttc_levels
    }
    for role, col in (("follower", "max_drac"), ("leader", "max_drac_as_leader")):
        for thr in drac_thresholds:
            out[f"drac_{role}_above_{threshold_key(thr)}"] = lambda v, col=col, thr=thr: (
                v[col] > thr
            ).astype(float)
    for thr in drac_thresholds:  # MDRAC, either role (inf: TTC below the reaction time)
        out[f"mdrac_above_{threshold_key(thr)}"] = lambda v, thr=thr: (
            (np.maximum(v["max_mdrac"], v["max_mdrac_as_leader"]) > thr).astype(float)
            if "max_mdrac" in v
            else pd.Series(np.nan, index=v.index)
        )
    for level in pet_levels:  # PET of the vehicle's lane changes (NaN: it changed none)
        out[f"pet_below_{threshold_key(level)}"] = lambda v, level=level: (
            (v["min_pet"] < level).astype(float).where(v["min_pet"].notna())
            if "min_pet" in v
            else pd.Series(np.nan, index=v.index)
        )
    # the paper's Fig. 14 as one number: the per-vehicle max DRAC (either role; a role without
    # a value: the other), capped at DRAC_CAP -- a gap near 0 makes DRAC unbounded, and a few
    # closest encounters would set an uncapped mean; a vehicle above the cap counts at the cap
    out["max_drac"] = lambda v: np.fmax(v["max_drac"], v["max_drac_as_leader"]).clip(upper=DRAC_CAP)
    out["max_decel"] = lambda v: v["max_decel"].astype(float)
    out["max_jerk"] = lambda v: v["max_jerk"].astype(float)
    return out


#: what an outcome a page names as primary endpoint measures (others are named by key alone)
OUTCOME_MEANINGS = {
    "max_drac": f"the population's mean per-vehicle max DRAC, either role, capped at {DRAC_CAP:g} m/s²",
    "throughput": "vehicles leaving the segment in the measured period",
}


def _cell_outcome(summary, name: str) -> float:
    if name == "harm_events":
        return float(summary.get("emergency_brakes", np.nan)) + float(summary.get("collisions", np.nan))
    return float(summary.get(name, np.nan))


def endpoint_tables(
    cells: pd.DataFrame,
    vehicles: dict,
    rule: PopulationRule,
    *,
    primary_comparison: tuple[str, str],
    primary_safety: str,
    primary_efficiency: str,
    ttc_levels=(1.5,),
    drac_thresholds=DRAC_THRESHOLDS,
    resamples: int = 2000,
    boot_seed: int = 0,
    effects: dict | None = None,
    claims: dict | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(every comparison x outcome x population x penetration with its statistics, family and
    Holm-adjusted verdict; the per-seed values beside them). ``claims``: per primary outcome
    the effect claimed for it, relative to the reference arm's mean — one value, or one per
    penetration — tested as the null (:func:`claim_test`, Holm within the primary family)."""
    outcomes = vehicle_outcomes(ttc_levels, drac_thresholds)
    rows, per_seed = [], []
    for pen, g in _per_penetration(cells):
        values: dict = {}  # (seed, warning, population) -> per-vehicle outcome frame
        cell_values: dict = {}  # (seed, warning) -> {outcome: value}
        for seed, gs in g.groupby("seed"):
            seed = int(seed)
            pop = primary_population(vehicles, seed, pen, rule)
            runs = {r.warning: _cell_vehicles(vehicles, r.warning, pen, seed) for r in gs.itertuples()}
            changed = set()
            for v in runs.values():
                if v is not None and "lc" in v:
                    changed |= set(v.loc[v["lc"] & v["vehicle"].isin(pop), "vehicle"])
            for r in gs.itertuples():
                cell_values[seed, r.warning] = {c: _cell_outcome(r._asdict(), c) for c in CELL_OUTCOMES}
                v = runs[r.warning]
                if v is None:
                    continue
                fixed = v[v["vehicle"].isin(pop)].set_index("vehicle")
                frame = pd.DataFrame({k: f(fixed) for k, f in outcomes.items()}, index=fixed.index)
                values[seed, r.warning, "population"] = frame
                values[seed, r.warning, "lc_subgroup"] = frame[frame.index.isin(changed)]
                per_seed.append(
                    {
                        "penetration": pen,
                        "seed": seed,
                        "warning": r.warning,
                        "population": len(pop),
                        "measured": len(fixed),
                        "lc_subgroup": int(fixed.index.isin(changed).sum()),
                        **cell_values[seed, r.warning],
                        **frame.mean().to_dict(),
                    }
                )
        seeds = sorted({k[0] for k in cell_values})
        for a, b in COMPARISONS:
            if not any((s, a) in cell_values for s in seeds) or not any((s, b) in cell_values for s in seeds):
                continue
            for name in CELL_OUTCOMES:
                both = [s for s in seeds if (s, a) in cell_values and (s, b) in cell_values]
                d = [cell_values[s, a][name] - cell_values[s, b][name] for s in both]
                ref = float(pd.Series([cell_values[s, b][name] for s in both], dtype=float).mean())
                rows.append(
                    {"penetration": pen, "outcome": name, "population": "cells", "comparison": f"{a} - {b}"}
                    | paired_seed_test(d)
                    | {"reference_mean": ref, "_d": d}
                )
            for name in outcomes:
                for population in POPULATIONS:
                    d, clusters, events, refs = [], [], 0, []
                    for s in seeds:
                        va, vb = values.get((s, a, population)), values.get((s, b, population))
                        if va is None or vb is None:
                            continue
                        d.append(va[name].mean() - vb[name].mean())
                        refs.append(vb[name].mean())
                        both = va[name].to_frame("a").join(vb[name].to_frame("b"), how="inner").dropna()
                        clusters.append((both["a"] - both["b"]).to_numpy())
                        events += len(both)
                    event_mean, lo, hi = cluster_bootstrap(clusters, resamples, boot_seed)
                    rows.append(
                        {
                            "penetration": pen,
                            "outcome": name,
                            "population": population,
                            "comparison": f"{a} - {b}",
                        }
                        | paired_seed_test(d)
                        | {"events": events, "event_difference": event_mean, "event_lo": lo, "event_hi": hi}
                        | {"reference_mean": float(pd.Series(refs, dtype=float).mean()), "_d": d}
                    )
    table = pd.DataFrame(rows)
    if table.empty:
        return table, pd.DataFrame(per_seed)
    primary = (table["comparison"] == " - ".join(primary_comparison)) & (
        ((table["outcome"] == primary_safety) & (table["population"] == "population"))
        | (table["outcome"] == primary_efficiency)
    )
    table.insert(0, "family", np.where(primary, "primary", "secondary"))
    table["p_holm"] = np.nan
    for fam in ("primary", "secondary"):
        sel = table["family"] == fam
        table.loc[sel, "p_holm"] = holm(table.loc[sel, "p"].to_numpy())
    table["verdict"] = [verdict(d, p) for d, p in zip(table["difference"], table["p_holm"])]
    # power of the primary endpoints for the effect stated in the config (relative to the
    # reference arm's mean), from the spread of these per-seed differences
    rel = table["outcome"].map(dict(effects or {}))
    table["effect"] = np.where(table["family"] == "primary", rel * table["reference_mean"], np.nan)
    table["seeds_for_80pct_power"] = [
        seeds_for_power(sd, e) if np.isfinite(e) else np.nan for sd, e in zip(table["sd"], table["effect"])
    ]
    # the claim as the null: could these seeds have shown that it does not hold?
    rel_claim = [
        _claim_for(claims, o, pen) if fam == "primary" else np.nan
        for fam, o, pen in zip(table["family"], table["outcome"], table["penetration"])
    ]
    table["claim"] = np.asarray(rel_claim, dtype=float) * table["reference_mean"]
    table["p_claim"] = [claim_test(d, c) for d, c in zip(table["_d"], table["claim"])]
    table["p_claim_holm"] = holm(table["p_claim"].to_numpy())  # NaN outside the primary family
    table["claim_verdict"] = [claim_verdict(p) for p in table["p_claim_holm"]]
    return table.drop(columns="_d"), pd.DataFrame(per_seed)


def claims_from_config(raw, primary: tuple[str, ...]) -> dict:
    """``endpoints.claims`` checked: a primary outcome -> a relative effect, or penetration -> one."""
    out: dict = {}
    for outcome, value in (raw or {}).items():
        field = f"endpoints.claims.{outcome}"
        if outcome not in primary:
            raise ConfigError(field, f"only the primary endpoints ({', '.join(primary)}) take a claim")
        by_pen = value if isinstance(value, dict) else {None: value}
        for pen, v in by_pen.items():
            where = field if pen is None else f"{field}.{pen}"
            if pen is not None and not (isinstance(pen, (int, float)) and 0 < pen <= 1):
                raise ConfigError(where, f"a penetration must be a number in (0, 1], got {pen!r}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v == 0:
                raise ConfigError(where, f"the claimed relative effect must be a nonzero number, got {v!r}")
        if isinstance(value, dict):
            out[outcome] = {float(p): float(v) for p, v in value.items()}
        else:
            out[outcome] = float(value)
    return out


def _claim_for(claims: dict | None, outcome: str, penetration: float) -> float:
    """The relative effect claimed for ``outcome`` at ``penetration`` (NaN: none)."""
    c = (claims or {}).get(outcome)
    if c is None:
        return np.nan
    if not isinstance(c, dict):
        return float(c)
    for pen, value in c.items():
        if np.isclose(float(pen), penetration):
            return float(value)
    return np.nan


#: the columns of the endpoint tables a reader compares by (endpoints.csv has them all)
ENDPOINT_COLUMNS = [
    "penetration",
    "outcome",
    "population",
    "comparison",
    "seeds",
    "difference",
    "ci95",
    "seeds_up",
    "seeds_down",
    "p_sign",
    "p",
    "p_holm",
    "verdict",
    "mde",
    "effect",
    "seeds_for_80pct_power",
    "claim",
    "p_claim_holm",
    "claim_verdict",
    "events",
    "event_difference",
    "event_lo",
    "event_hi",
]


#: a run whose merge area averaged below this speed (m/s) is named as gridlocked
GRIDLOCK_SPEED_MPS = 1.0
#: a run in which one vehicle stood this long (s) without interruption is named as deadlocked:
#: in the no-warning cells without a deadlock the longest standstill was 37-108 s, in those
#: with one 191-324 s (docs/decisions.md, "Deadlocks")
DEADLOCK_STANDSTILL_S = 150.0


def outlier_cells(cells: pd.DataFrame) -> pd.DataFrame:
    """Cells to name beside the statistics: teleports, collisions or gridlock."""
    rows = []
    for r in cells.itertuples():
        s = r._asdict()
        why = []
        if s.get("teleports", 0) > 0:
            why.append(f"{int(s['teleports'])} teleports")
        if s.get("collisions", 0) > 0:
            why.append(f"{int(s['collisions'])} collisions")
        speed = s.get("mean_speed_merge_area_mps", np.nan)
        if np.isfinite(speed) and speed < GRIDLOCK_SPEED_MPS:
            why.append(f"gridlock (merge-area speed {speed:.2f} m/s)")
        stood = s.get("longest_standstill_s", np.nan)
        if np.isfinite(stood) and stood >= DEADLOCK_STANDSTILL_S:
            why.append(f"deadlock (a vehicle stood {stood:.0f} s)")
        if why:
            rows.append(
                {
                    "warning": r.warning,
                    "penetration": r.penetration,
                    "seed": int(r.seed),
                    "why": ", ".join(why),
                }
            )
    return pd.DataFrame(rows, columns=["warning", "penetration", "seed", "why"])
