"""Closed-loop evaluation cell in SUMO: ``lcew-simulate warning=lcew penetration=0.15 seed=2``.

Writes to ``<out_dir>/`` (all logged to MLflow):

* ``summary.json``: throughput, DRAC tail shares, warnings, reactions, collisions, emergency
  brakes, teleports, the achieved share of equipped LC vehicles, wall times, reaction fits;
* ``per_vehicle.parquet``: per LC vehicle ``vehicle, max_drac`` (as follower),
  ``max_drac_as_leader`` (of its follower), ``box_overlap_steps, max_jerk, max_decel,
  equipped, lc, origin, equip_draw, reactions``; ``all_vehicles.parquet``: the same for every
  vehicle on the segment (Table 3's primary population is drawn from it);
* ``insertions.parquet``: ``vehicle, depart_s, depart_lane, speed_factor`` of every inserted
  vehicle (``table3`` checks them identical under every method of a seed);
* ``per_minute.csv``: per measured minute ``minute, mean_speed_mps, density_veh_per_km,
  density_veh_per_km_lane, outflow_veh_per_h`` in the merge area (is it congested throughout?);
* ``reactions.parquet``: ``time, vehicle, location, kind, accel_drawn, accel`` (commanded)
  of every reaction;
* ``ssm_check.json`` with ``ssm_check=true``: our DRAC against SUMO's SSM device on this run.
"""

from __future__ import annotations

import dataclasses
import logging
import tempfile
from pathlib import Path

import pandas as pd
from omegaconf import DictConfig

from lcew.config import check_int, check_number, from_mapping
from lcew.data.extraction import read_extraction_meta
from lcew.errors import ConfigError, require_upstream
from lcew.io import atomic_dir, write_json
from lcew.pipeline import stages
from lcew.pipeline.tracking import stage_run
from lcew.risk.warnings import WarningConfig
from lcew.simulation.closed_loop import ClosedLoopConfig, run_closed_loop
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.placebo import DosePlacebo
from lcew.simulation.reactions import fit_reactions

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> dict:
    import mlflow

    plain = stages.resolved(cfg)
    # the top-level values the user types (sim.* interpolates them): named as typed
    check_number("penetration", plain["penetration"], low=0.0, high=1.0)
    check_int("seed", plain["seed"], minimum=0)
    threads = check_int("threads", plain["threads"], minimum=0)
    scenario = from_mapping(ScenarioConfig, plain["scenario"], "scenario")
    sim = from_mapping(SimConfig, plain["sim"], "sim")
    if sim.seed == cfg.record_seed:
        raise ConfigError("seed", f"{sim.seed} is the recording's seed: evaluate on other seeds")
    require_upstream(cfg.extracted_dir, "extract")  # after the config checks: they need no data
    kind = from_mapping(WarningConfig, plain["warning"], "warning").kind
    cl = from_mapping(ClosedLoopConfig, plain["closed_loop"], "closed_loop")
    dose = kind == "placebo" and cfg.placebo_match == "episodes"
    if cfg.placebo_match not in ("episodes", "rate"):
        raise ConfigError("placebo_match", f"must be 'episodes' or 'rate', got {cfg.placebo_match!r}")
    if kind == "placebo" and not dose and not cfg.warning.placebo_rate:
        cfg = placebo_from_lcew(cfg)
        plain = stages.resolved(cfg)
    lcew_cell = Path(cfg.placebo_rate_from).parent
    if dose and not (lcew_cell / "warnings.parquet").exists():
        raise ConfigError(
            "placebo_rate_from",
            f"{lcew_cell / 'warnings.parquet'} does not exist: run the LCEW cell of this penetration "
            "and seed first (`dvc repro simulate_lcew`), or placebo_match=rate",
        )
    checkpoint = None
    if kind == "lcew":  # a file, or a registered model: models:/lcew-stgcnn-mi@warning
        # MLflow's pyfunc and Lightning take seconds to import: a none / ttc / placebo cell skips them
        from lcew.pipeline.registry import resolve_checkpoint  # noqa: PLC0415 (import cost, above)

        checkpoint = require_upstream(resolve_checkpoint(cfg.checkpoint, cfg.tracking.store_dir), "train")
    out_dir = Path(cfg.out_dir)
    inputs = (
        [Path(cfg.extracted_dir)]
        + ([checkpoint] if kind == "lcew" else [])
        + (
            [Path(cfg.placebo_rate_from)]
            if kind == "placebo" and Path(cfg.placebo_rate_from).exists()
            else []
        )
        + ([lcew_cell / "warnings.parquet"] if dose else [])
    )
    identity = stages.cell_identity(plain, entry="lcew.pipeline.simulate", inputs=tuple(inputs))
    done = finished_cell(out_dir, identity)
    if done is not None:
        log.info("%s p%s seed %s is complete; not rerun (%s)", kind, sim.penetration, sim.seed, out_dir)
        return done
    accel, decel = fit_reactions(
        Path(cfg.extracted_dir), cl.reaction_max_accel, cl.reaction_max_decel, cl.reaction_min_magnitude
    )  # only for a cell that runs
    cl = dataclasses.replace(cl, accel=accel, decel=decel)
    if threads > 0:
        import torch

        torch.set_num_threads(threads)
    warner = None
    if dose:  # LCEW's episodes of each vehicle at random times of its LC window
        warner = DosePlacebo(
            pd.read_parquet(lcew_cell / "warnings.parquet"), seed=sim.seed, step_s=sim.step_length
        )
    elif kind != "none":
        from lcew.pipeline.online_warner import warner_from_config  # noqa: PLC0415 (import cost, see above)

        meta = read_extraction_meta(Path(cfg.extracted_dir))
        warner = warner_from_config(
            stages.resolved(cfg), obs_frames=meta.obs_frames, store_dir=cfg.tracking.store_dir
        )
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "simulate"),
        stage="simulate",
        params=plain,
        run_name=f"{kind}-p{sim.penetration}-seed{sim.seed}",
        tags={
            "warning": kind,
            "penetration": str(sim.penetration),
            "seed": str(sim.seed),
            "data.hash": identity["inputs"] or "",
        },
        datasets={
            "extraction": (Path(cfg.extracted_dir), "reactions", identity["inputs"]),
            **({"predictor": (checkpoint, "warner")} if kind == "lcew" else {}),
        },
    ):
        with atomic_dir(out_dir) as tmp:
            # SUMO's working files carry temporary paths and dates: not an output
            with tempfile.TemporaryDirectory(prefix="lcew-sumo-") as work:
                result = run_closed_loop(
                    scenario, sim, cl, warner, Path(work), progress=cfg.progress, ssm_check=cfg.ssm_check
                )
            summary = {
                **result.summary,
                **(dose_ratios(result.summary, lcew_cell / "summary.json") if kind == "placebo" else {}),
                "warning": kind,
                "placebo_match": cfg.placebo_match if kind == "placebo" else None,
                "placebo_rate": float(cfg.warning.placebo_rate),
                # episodes handed on from vehicles whose LC window ended first / never given
                **(
                    {
                        "placebo_carried_episodes": warner.carried,
                        "placebo_undelivered_episodes": warner.undelivered,
                    }
                    if isinstance(warner, DosePlacebo)
                    else {}
                ),
                "accel_fit": dataclasses.asdict(accel),
                "decel_fit": dataclasses.asdict(decel),
            }
            result.per_vehicle.to_parquet(tmp / "per_vehicle.parquet", index=False)
            result.every.to_parquet(tmp / "all_vehicles.parquet", index=False)
            result.insertions.to_parquet(tmp / "insertions.parquet", index=False)
            result.per_minute.to_csv(tmp / "per_minute.csv", index=False)
            result.reactions.to_parquet(tmp / "reactions.parquet", index=False)
            result.warnings.to_parquet(tmp / "warnings.parquet", index=False)
            if result.ssm_check is not None:
                write_json(tmp / "ssm_check.json", result.ssm_check)
                summary["ssm_check"] = result.ssm_check
            write_json(tmp / "summary.json", summary)
            write_json(tmp / "identity.json", identity)
        mlflow.log_metrics(
            {
                k: float(v)
                for k, v in summary.items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)
            }
        )
        for row in result.per_minute.itertuples():
            mlflow.log_metrics(
                {
                    "minute_mean_speed_mps": row.mean_speed_mps,
                    "minute_density_veh_per_km_lane": row.density_veh_per_km_lane,
                },
                step=int(row.minute),
            )
        mlflow.log_artifacts(str(out_dir))
    log.info(
        "%s p%s seed %s: throughput %d, %d ego-steps (%d warned), %d reactions, %.0f s SUMO + %.0f s warner",
        kind,
        sim.penetration,
        sim.seed,
        summary["throughput"],
        summary["ego_steps"],
        summary["ego_steps_warned"],
        summary["reactions"],
        summary["wall_sumo_s"],
        summary["wall_warner_s"],
    )
    return summary


#: the dose a placebo cell is matched to LCEW's on (Table 3's dose table)
DOSE_KEYS = ("reactions", "short_type_vehicle_s", "warning_episodes", "ego_steps_warned")


def dose_ratios(summary: dict, lcew_summary: Path) -> dict:
    """The placebo's dose over LCEW's of the same penetration and seed (1: matched)."""
    import json

    if not lcew_summary.exists():
        return {}
    lcew = json.loads(lcew_summary.read_text())
    return {
        f"dose_ratio_{k}": (float(summary[k]) / float(lcew[k]) if lcew.get(k) else None)
        for k in DOSE_KEYS
        if k in summary
    }


def finished_cell(out_dir: Path, identity: dict) -> dict | None:
    """The summary of a complete cell computed from the same config, code and inputs."""
    import json

    ident, summary = out_dir / "identity.json", out_dir / "summary.json"
    if (
        ident.exists()
        and summary.exists()
        and json.loads(ident.read_text()) == json.loads(json.dumps(identity))
    ):
        return json.loads(summary.read_text())
    return None


def placebo_from_lcew(cfg: DictConfig) -> DictConfig:
    """The placebo warns at the rate and front share LCEW measured in its cell of the same
    penetration and seed (``placebo_rate_from``)."""
    import json

    from omegaconf import OmegaConf

    path = Path(cfg.placebo_rate_from)
    if not path.exists():
        raise ConfigError(
            "placebo_rate_from",
            f"{path} does not exist: run the LCEW cell first "
            "(`dvc repro simulate_lcew`) or set warning.placebo_rate",
        )
    lcew = json.loads(path.read_text())
    cfg = OmegaConf.create(stages.resolved(cfg))  # a writable copy
    cfg.warning.placebo_rate = float(lcew["warn_rate_per_ego_step"])
    cfg.warning.placebo_front_share = float(lcew["warn_front_share"])
    cfg.warning.placebo_seed = int(cfg.seed)
    return cfg


@stages.stage_main("simulate")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
