"""``lcew-table3``: Table 3 (throughput and the paired comparisons of none / placebo /
TTC / LCEW with 95 % intervals), the safety tables (fixed primary population; all LC vehicles
as secondary), per-cell counts, the SSM cross-check and Figs. 14-15 over the closed-loop cells."""

from __future__ import annotations

import logging
import math
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from lcew.io import atomic_dir, write_json
from lcew.pipeline import headline, stages
from lcew.pipeline.tracking import stage_run
from lcew.simulation.comparison import (
    DOSE_TOLERANCE,
    ENDPOINT_COLUMNS,
    PopulationRule,
    check_pairing,
    claims_from_config,
    count_table,
    distribution_figures,
    dose_table,
    endpoint_tables,
    load_cells,
    outlier_cells,
    population_window,
    safety_tables,
    ssm_section,
    table3,
    tail_samples,
)
from lcew.simulation.tail import pot_comparison, pot_table

log = logging.getLogger(__name__)


def measured_period(cells) -> str:
    """The measured period the cells counted throughput over ("15 min"), from the cells."""
    if "measured_min" not in cells.columns or cells["measured_min"].isna().all():
        return "the measured period"  # cells from before the summary recorded it
    periods = sorted(set(cells["measured_min"].dropna().astype(float)))
    return " / ".join(f"{m:g}" for m in periods) + " min"


def run(cfg: DictConfig) -> dict:
    import mlflow
    import pandas as pd

    ep = cfg.endpoints
    raw_claims = OmegaConf.to_container(ep.claims, resolve=True) if ep.get("claims") else None
    claims = claims_from_config(raw_claims, (ep.safety, ep.efficiency))
    cells, vehicles, insertions = load_cells(Path(cfg.simulations_dir))
    pairing = check_pairing(insertions)
    ego_kinds = tuple(cfg.ego_kinds)
    t3 = table3(cells)
    thresholds = tuple(float(t) for t in cfg.drac_thresholds)
    window = population_window(cells, float(ep.population_depart_margin_s))
    rule = PopulationRule(ego_kinds, insertions, window)
    primary, secondary = safety_tables(cells, vehicles, rule, thresholds)
    endpoints, per_seed = endpoint_tables(
        cells,
        vehicles,
        rule,
        primary_comparison=tuple(ep.comparison),
        primary_safety=ep.safety,
        primary_efficiency=ep.efficiency,
        ttc_levels=tuple(float(t) for t in cfg.ttc_levels_s),
        drac_thresholds=thresholds,
        resamples=int(ep.bootstrap_resamples),
        boot_seed=int(ep.bootstrap_seed),
        effects={k: float(v) for k, v in ep.effects.items()},
        claims=claims,
    )
    tc = cfg.tail
    samples = tail_samples(cells, vehicles, rule)
    tail_args = (float(tc.threshold), thresholds, int(tc.min_exceedances), int(tc.bootstrap_resamples))
    tail = pot_table(samples, *tail_args, int(tc.bootstrap_seed))
    tail_diff = pot_comparison(samples, tuple(ep.comparison), *tail_args, int(tc.bootstrap_seed))
    outliers = outlier_cells(cells)
    counts = count_table(cells)
    dose = dose_table(cells)
    ssm = ssm_section(Path(cfg.ssm_check_dir), cells)
    period = measured_period(cells)
    md = (
        f"## Table 3: throughput (vehicles leaving the segment in {period}), paired by seed\n\n"
        "Differences are means of per-seed differences with 95 % t intervals; `_mde` is the "
        "smallest difference these seeds detect (5 %, power 80 %).\n\n"
        + t3.to_markdown(index=False, floatfmt=".3g")
        + "\n\n"
        + endpoints_markdown(endpoints, ep)
        + tail_markdown(tail, tail_diff, float(tc.threshold))
        + outliers_markdown(outliers)
        + "\n## Safety, primary population (equipped vehicles fixed by the demand, paired by id)\n\n"
        + primary.to_markdown(index=False, floatfmt=".3g")
        + "\n\n## Safety per method: primary and secondary (all LC vehicles of each run)\n\n"
        + secondary.to_markdown(index=False, floatfmt=".3g")
        + dose_markdown(dose)
        + "\n\n## Per-cell counts (means with 95 % intervals)\n\n"
        + counts.to_markdown(index=False, floatfmt=".3g")
        + "\n"
        + (
            ""
            if ssm is None
            else "\n## DRAC against SUMO's SSM device (one run)\n\n"
            + pd.DataFrame([ssm]).T.rename(columns={0: "value"}).to_markdown()
            + "\n"
        )
        + f"\nPairing checked: {pairing['cells_checked']} cells of {pairing['seeds_checked']} "
        "seeds have identical insertion lists (vehicle, scheduled departure, lane, speed "
        "factor) per seed; the actual insertion time differed from the no-warning run's for "
        f"{100 * pairing['actual_insertion_time_differs_share']:.1f} % of the vehicles "
        "(a full entry lane delays an insertion).\n"
    )
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "table3"),
        stage="table3",
        params=stages.resolved(cfg),
        run_name="table3",
    ):
        with atomic_dir(Path(cfg.out_dir)) as tmp:
            t3.to_csv(tmp / "table3.csv", index=False)
            primary.to_csv(tmp / "safety_primary.csv", index=False)
            secondary.to_csv(tmp / "safety.csv", index=False)
            counts.to_csv(tmp / "counts.csv", index=False)
            dose.to_csv(tmp / "dose.csv", index=False)
            endpoints.to_csv(tmp / "endpoints.csv", index=False)
            per_seed.to_csv(tmp / "per_seed.csv", index=False)
            outliers.to_csv(tmp / "outliers.csv", index=False)
            tail.to_csv(tmp / "tail.csv", index=False)
            tail_diff.to_csv(tmp / "tail_comparison.csv", index=False)
            (tmp / "table3.md").write_text(md)
            write_json(tmp / "meta.json", {"measured_period": period})
            figures = distribution_figures(cells, vehicles, rule, thresholds)
            for name, fig in figures.items():
                fig.savefig(tmp / name, dpi=120)
        flat = {
            f"p{r['penetration']}/{k}": float(v)
            for r in t3.to_dict("records")
            for k, v in r.items()
            if k != "penetration" and not k.endswith(("_ci95", "_mde"))
        }
        flat.update(
            {
                f"p{r['penetration']}/{r['measure']}/{r['comparison'].replace(' ', '')}": float(
                    r["difference"]
                )
                for r in primary.to_dict("records")
            }
        )
        if len(endpoints):
            for r in endpoints[endpoints["family"] == "primary"].to_dict("records"):
                key = f"p{r['penetration']}/primary/{r['outcome']}"
                flat.update({f"{key}/difference": r["difference"], f"{key}/p_holm": r["p_holm"]})
                flat[f"{key}/mde"] = r["mde"]
                flat[f"{key}/seeds_for_80pct_power"] = r["seeds_for_80pct_power"]
                flat[f"{key}/claim"] = r["claim"]
                flat[f"{key}/p_claim_holm"] = r["p_claim_holm"]
        for r in tail.to_dict("records"):
            flat[f"p{r['penetration']}/tail/{r['warning']}/drac_gt_{r['level']:g}"] = r["p_pot"]
        for r in tail_diff.to_dict("records"):
            key = f"p{r['penetration']}/tail/{r['comparison'].replace(' ', '')}/drac_gt_{r['level']:g}"
            flat[key] = r["difference"]
        if ssm is not None:
            flat.update({f"ssm_check/{k}": float(v) for k, v in ssm.items()})
        # dvc metrics and MLflow take finite numbers (a missing pairing gives NaN)
        flat = {k: v for k, v in flat.items() if math.isfinite(v)}
        write_json(cfg.summary_file, flat)
        write_json(cfg.metrics_file, headline.table3(flat))
        mlflow.log_metrics({k.replace("/", "_").replace("-", "_minus_"): v for k, v in flat.items()})
        for name, table in (
            ("table3", t3),
            ("safety_primary", primary),
            ("safety", secondary),
            ("counts", counts),
            ("dose", dose),
            ("endpoints", endpoints),
            ("tail", tail),
        ):
            mlflow.log_table(table, artifact_file=f"{name}.json")
        mlflow.log_artifacts(cfg.out_dir)
    log.info(
        "Table 3 over %d cells (vehicles leaving the segment in %s):\n%s",
        len(cells),
        period,
        t3.to_markdown(index=False, floatfmt=".3g"),
    )
    return flat


def endpoints_markdown(endpoints, ep) -> str:
    """The primary endpoints (named in conf/table3.yaml before the run) and the secondary
    comparisons that Holm's adjustment keeps below 5 %."""
    if endpoints.empty:
        return ""
    cols = [c for c in ENDPOINT_COLUMNS if c in endpoints]
    primary = endpoints[endpoints["family"] == "primary"][cols]
    secondary = endpoints[(endpoints["family"] == "secondary") & (endpoints["verdict"] != "cannot tell")][
        cols
    ]
    return (
        f"## Primary endpoints ({' - '.join(ep.comparison)}): safety `{ep.safety}` over the "
        f"population fixed by the demand, efficiency `{ep.efficiency}`\n\n"
        "Per-seed differences (mean, 95 % t interval, seeds up / down and the sign test's p, the "
        "paired t test's p and its Holm adjustment over the primary family, the minimum detectable "
        "difference); `event_*`: the per-vehicle differences pooled over seeds with a cluster "
        "bootstrap interval (seeds resampled). `cannot tell`: Holm-adjusted p >= 0.05. `claim`: "
        "the effect claimed (conf/table3.yaml `endpoints.claims`, the paper's), tested as the "
        "null against a smaller effect (one-sided paired t, Holm over the primary family): "
        "`ruled out` when these seeds reject it.\n\n"
        + primary.to_markdown(index=False, floatfmt=".3g")
        + f"\n\n## Secondary comparisons with a Holm-adjusted p < 0.05 ({len(secondary)} of "
        f"{int((endpoints['family'] == 'secondary').sum())}; all in endpoints.csv)\n\n"
        + (secondary.to_markdown(index=False, floatfmt=".3g") if len(secondary) else "none")
        + "\n"
    )


def tail_markdown(tail, tail_diff, threshold: float) -> str:
    """The peaks-over-threshold estimates of the DRAC tail and the primary comparison's."""
    if tail.empty:
        return ""
    return (
        f"\n## DRAC tail, peaks over threshold (GPD fitted above {threshold:g} m/s², primary "
        "population, max DRAC of either role)\n\n"
        "`p_empirical`: the share above the level; `p_pot`: the fitted tail probability, with a "
        "95 % interval from resampling seeds; no fit with too few excesses (`note`).\n\n"
        + tail.to_markdown(index=False, floatfmt=".3g")
        + "\n\n"
        + (tail_diff.to_markdown(index=False, floatfmt=".3g") + "\n" if len(tail_diff) else "")
    )


def dose_markdown(dose) -> str:
    if dose.empty:
        return ""
    return (
        "\n\n## Dose: the placebo against LCEW, per cell\n\n"
        "LCEW's warning sequence of each vehicle at a random start in its LC window; episodes a "
        "shorter window left out are carried over to another ego (`placebo_carried_episodes`). "
        f"`matched`: reactions and warned seconds (`short_type_vehicle_s`) both within "
        f"{100 * DOSE_TOLERANCE:.0f} % of LCEW's ({int(dose['matched'].sum())} of {len(dose)} cells).\n\n"
        + dose.to_markdown(index=False, floatfmt=".3g")
    )


def outliers_markdown(outliers) -> str:
    if outliers.empty:
        return "\n## Outlier cells\n\nnone (no teleports, collisions or gridlock)\n"
    return "\n## Outlier cells (named, not dropped)\n\n" + outliers.to_markdown(index=False) + "\n"


@stages.stage_main("table3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
