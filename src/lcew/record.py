"""Stage `record`: a naturalistic SUMO run of the on-ramp merge, written in the INTERACTION
trackfile schema plus a lanelet2 map (``python -m lcew.record record.duration_min=40 sim.seed=3``)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from lcew import headline, stages
from lcew.config import from_mapping
from lcew.io import write_json
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.recorder import RecordConfig, record


def typed_configs(cfg: DictConfig) -> tuple[ScenarioConfig, SimConfig, RecordConfig]:
    """Validated configs; raises ConfigError naming the field (before SUMO starts)."""
    plain = stages.resolved(cfg)
    return (
        from_mapping(ScenarioConfig, plain["scenario"], "scenario"),
        from_mapping(SimConfig, plain["sim"], "sim"),
        from_mapping(RecordConfig, plain["record"], "record"),
    )


def run(cfg: DictConfig) -> dict:
    scenario, sim, rec = typed_configs(cfg)
    summary = record(
        scenario,
        sim,
        rec,
        out_dir=Path(cfg.out_dir),
        summary_file=Path(cfg.summary_file),
        per_minute_file=Path(cfg.per_minute_file),
        store_dir=cfg.tracking.store_dir,
        experiment=stages.experiment_name(cfg, "record"),
        params=stages.resolved(cfg),
        progress=cfg.progress,
    )
    write_json(cfg.metrics_file, headline.pick(summary, headline.RECORD))
    return summary


@stages.stage_main("record")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
