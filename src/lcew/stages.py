"""What every stage entry point shares: where configs live, and config -> typed objects."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

#: conf/ at the repository root (the package is installed in editable mode from src/)
CONF_DIR = str(Path(__file__).resolve().parents[2] / "conf")
HYDRA_VERSION = "1.3"


def resolved(cfg: DictConfig) -> dict[str, Any]:
    """The config as plain containers, interpolations resolved (what MLflow logs)."""
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


def experiment_name(cfg: DictConfig, stage: str) -> str:
    return f"{cfg.tracking.experiment_prefix}/{stage}"


def make_warner(cfg: DictConfig, *, obs_frames: int, profile: bool = False):
    """The online Warner a command's config asks for: ``cfg.warning`` (conf/warning/: none |
    ttc | lcew | placebo), ``cfg.roi`` (conf/roi/, the extraction's rule), the MI settings of
    the mi stage (``cfg.mi_config_file``) and, for lcew, the predictor in ``cfg.checkpoint``
    (its kernel; its horizon must be ``warning.horizon``)."""
    from pathlib import Path

    from lcew.config import from_mapping
    from lcew.data.roi import RoiConfig
    from lcew.errors import ConfigError
    from lcew.kernels.adjacency import MiConfig
    from lcew.risk.warner import Warner, WarnerConfig
    from lcew.risk.warnings import WarningConfig

    plain = resolved(cfg)
    warning = from_mapping(WarningConfig, plain["warning"], "warning")
    roi = from_mapping(RoiConfig, plain["roi"], "roi")
    mi_cfg = from_mapping(MiConfig, OmegaConf.to_container(OmegaConf.load(cfg.mi_config_file))["mi"], "mi")
    predictor, kernel = None, "mi"
    if warning.kind == "lcew":
        from lcew.models.training import load_predictor

        model = load_predictor(Path(cfg.checkpoint))
        kernel = model.hparams.kernel
        if int(model.hparams.horizon) != warning.horizon:
            raise ConfigError("warning.horizon", f"{warning.horizon} frames, but checkpoint "
                              f"{cfg.checkpoint} predicts {int(model.hparams.horizon)}")
        predictor = lambda x, a, m: model(x, a, m)  # noqa: E731
    return Warner(WarnerConfig(obs_frames=obs_frames, horizon=warning.horizon, kernel=kernel,
                               roi=roi, mi=mi_cfg, warning=warning), predictor, profile=profile)
