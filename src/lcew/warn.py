"""``python -m lcew.warn``: warnings per frame over a recording's LC processes, from the
online Warner (the same object the closed-loop simulation uses)."""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from lcew import stages
from lcew.config import from_mapping
from lcew.data.extraction import read_extraction_meta
from lcew.data.roi import RoiConfig
from lcew.io import atomic_file
from lcew.kernels.adjacency import MiConfig
from lcew.risk.offline import warn_over_recording
from lcew.risk.warner import STATE_COLUMNS, WarnerConfig
from lcew.risk.warnings import WarningConfig

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> pd.DataFrame:
    plain = stages.resolved(cfg)
    warning = from_mapping(WarningConfig, plain["warning"], "warning")
    mi_cfg = from_mapping(MiConfig, OmegaConf.to_container(OmegaConf.load(cfg.mi_config_file))["mi"], "mi")
    extracted = Path(cfg.extracted_dir)
    meta = read_extraction_meta(extracted)
    predictor, kernel, horizon = None, "mi", 20
    if warning.kind == "lcew":
        from lcew.models.training import load_predictor

        model = load_predictor(Path(cfg.checkpoint))
        kernel, horizon = model.hparams.kernel, model.hparams.horizon
        predictor = lambda x, a, m: model(x, a, m)  # noqa: E731
    wcfg = WarnerConfig(obs_frames=meta.obs_frames, horizon=horizon, kernel=kernel, roi=RoiConfig(),
                        mi=mi_cfg, warning=warning)
    tracks = pd.read_parquet(extracted / "tracks.parquet",
                             columns=["scene", "frame_id", *STATE_COLUMNS])
    events = pd.read_parquet(extracted / "events.parquet")
    if cfg.max_events:
        events = events.head(int(cfg.max_events))
    out = warn_over_recording(tracks, events, wcfg, predictor, progress=cfg.progress)
    with atomic_file(cfg.out_file) as tmp:
        out.to_parquet(tmp, index=False)
    log.info("%d ego-frames, %d with a warning (%s) -> %s", len(out), int(out["warn"].sum()),
             warning.kind, cfg.out_file)
    return out


@hydra.main(version_base=stages.HYDRA_VERSION, config_path=stages.CONF_DIR, config_name="warn")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
