"""Stage `record`: a naturalistic SUMO run of the on-ramp merge, written in the INTERACTION
trackfile schema plus a lanelet2 map (``lcew-record record.duration_min=40 sim.seed=3``)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from omegaconf import DictConfig

from lcew.config import from_mapping
from lcew.io import atomic_dir, atomic_file, write_json
from lcew.pipeline import headline, stages
from lcew.pipeline.tracking import hash_paths, stage_run
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.recorder import (
    MAP_FILE,
    TRACKS_FILE,
    RecordConfig,
    run_recording,
    speed_density_figure,
    summarize,
)

log = logging.getLogger(__name__)


def typed_configs(cfg: DictConfig) -> tuple[ScenarioConfig, SimConfig, RecordConfig]:
    """Validated configs; raises ConfigError naming the field (before SUMO starts)."""
    plain = stages.resolved(cfg)
    return (
        from_mapping(ScenarioConfig, plain["scenario"], "scenario"),
        from_mapping(SimConfig, plain["sim"], "sim"),
        from_mapping(RecordConfig, plain["record"], "record"),
    )


def run(cfg: DictConfig) -> dict:
    """The recording, its summary and headline (``dvc metrics``), the per-minute CSV (``dvc
    plots``) and one MLflow run with the same numbers and a speed-density figure."""
    import mlflow  # heavy (seconds): only when the stage runs, not for --help

    scenario, sim, rec = typed_configs(cfg)
    out_dir = Path(cfg.out_dir)
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "record"),
        stage="record",
        params=stages.resolved(cfg),
        run_name=f"record-seed{sim.seed}",
        tags={"scenario": scenario.name},
    ):
        t0 = time.perf_counter()
        with atomic_dir(out_dir) as tmp:
            tracks, counters = run_recording(scenario, sim, rec, tmp, progress=cfg.progress)
        wall = time.perf_counter() - t0
        summary, per_min, _ = summarize(tracks, counters, scenario, sim, rec)
        summary["wall_time_s"] = round(wall, 1)
        summary["trackfile_mb"] = round((out_dir / TRACKS_FILE).stat().st_size / 2**20, 2)
        write_json(cfg.summary_file, summary)
        with atomic_file(Path(cfg.per_minute_file)) as tmp_csv:
            per_min.round(4).to_csv(tmp_csv, index=False)
        mlflow.set_tag("data.hash", hash_paths(out_dir / TRACKS_FILE, out_dir / MAP_FILE))
        mlflow.log_metrics(
            {k: float(v) for k, v in summary.items() if isinstance(v, (int, float)) and k != "seed"}
        )
        for row in per_min.itertuples():
            mlflow.log_metrics(
                {
                    "minute_mean_speed_mps": row.mean_speed_mps,
                    "minute_density_veh_per_km_lane": row.density_veh_per_km_lane,
                },
                step=int(row.minute),
            )
        mlflow.log_table(per_min, artifact_file="record_per_minute.json")
        mlflow.log_artifact(str(cfg.summary_file))
        mlflow.log_artifact(str(out_dir / MAP_FILE))
        mlflow.log_figure(speed_density_figure(per_min), "speed_density.png")
        log.info(
            "recorded %d vehicles, %d mainline lane changes, %d ramp merges in %.0f s; "
            "merge-area speed %.2f m/s; collisions %d, teleports %d",
            summary["vehicles"],
            summary["lane_changes_mainline"],
            summary["ramp_merges"],
            wall,
            summary["mean_speed_merge_area_mps"],
            summary["collisions"],
            summary["teleports"],
        )
    write_json(cfg.metrics_file, headline.pick(summary, headline.RECORD))
    return summary


@stages.stage_main("record")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
