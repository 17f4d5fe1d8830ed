"""``lcew-warn``: warnings per frame over a recording's LC processes, from the
online Warner (the same object the closed-loop simulation uses)."""

from __future__ import annotations

import logging
from pathlib import Path

import mlflow
import pandas as pd
from omegaconf import DictConfig

from lcew.data.extraction import read_extraction_meta
from lcew.io import atomic_file
from lcew.pipeline import stages
from lcew.pipeline.online_warner import warner_from_config
from lcew.pipeline.tracking import stage_run
from lcew.risk.offline import warn_over_recording
from lcew.risk.warner import STATE_COLUMNS

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> pd.DataFrame:
    extracted = Path(cfg.extracted_dir)
    meta = read_extraction_meta(extracted)
    warner = warner_from_config(
        stages.resolved(cfg), obs_frames=meta.obs_frames, store_dir=cfg.tracking.store_dir
    )
    tracks = pd.read_parquet(extracted / "tracks.parquet", columns=["scene", "frame_id", *STATE_COLUMNS])
    events = pd.read_parquet(extracted / "events.parquet")
    if cfg.max_events:
        events = events.head(int(cfg.max_events))
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "warn"),
        stage="warn",
        params=stages.resolved(cfg),
        run_name=f"warn-{cfg.warning.kind}",
        tags={"warning": str(cfg.warning.kind)},
    ):
        out = warn_over_recording(tracks, events, warner, progress=cfg.progress)
        with atomic_file(cfg.out_file) as tmp:
            out.to_parquet(tmp, index=False)
        mlflow.log_metrics(
            {
                "ego_frames": float(len(out)),
                "ego_frames_warned": float(out["warn"].sum()) if len(out) else 0.0,
                "warned_share": float(out["warn"].mean()) if len(out) else 0.0,
                "lc_events": float(len(events)),
            }
        )
        mlflow.log_artifact(str(cfg.out_file))
    log.info(
        "%d ego-frames, %d with a warning (%s) -> %s",
        len(out),
        int(out["warn"].sum()),
        cfg.warning.kind,
        cfg.out_file,
    )
    return out


@stages.stage_main("warn")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
