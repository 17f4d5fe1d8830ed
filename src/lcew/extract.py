"""Stage `extract`: road frame, LC processes, ROI, Table 1 and samples from trackfiles + map.

``python -m lcew.extract`` (the recorded default) or
``python -m lcew.extract data=interaction data.path=DIR data.map_file=MAP.osm``."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from lcew import headline, stages
from lcew.config import from_mapping
from lcew.data.extraction import DataSourceConfig, extract_stage
from lcew.data.lane_changes import LaneChangeConfig
from lcew.data.roi import RoiConfig
from lcew.data.samples import SampleConfig
from lcew.io import write_json


def typed_configs(cfg: DictConfig):
    plain = stages.resolved(cfg)
    return (
        from_mapping(DataSourceConfig, plain["data"], "data"),
        from_mapping(LaneChangeConfig, plain["lc"], "lc"),
        from_mapping(RoiConfig, plain["roi"], "roi"),
        from_mapping(SampleConfig, plain["samples"], "samples"),
    )


def run(cfg: DictConfig) -> dict:
    src, lc, roi, samples = typed_configs(cfg)
    summary = extract_stage(
        src,
        lc,
        roi,
        samples,
        out_dir=Path(cfg.out_dir),
        summary_file=Path(cfg.summary_file),
        table1_file=Path(cfg.table1_file),
        store_dir=cfg.tracking.store_dir,
        experiment=stages.experiment_name(cfg, "extract"),
        params=stages.resolved(cfg),
        figure_events=cfg.figures.events,
        figure_seed=cfg.figures.seed,
    )
    write_json(cfg.metrics_file, headline.pick(summary, headline.EXTRACT))
    return summary


@stages.stage_main("extract")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
