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


def make_warner(kind: str, warning_params: dict, *, checkpoint: str, mi_config_file: str,
                obs_frames: int, horizon: int):
    """The online Warner a command asks for: ``kind`` none | ttc | lcew (the predictor from
    ``checkpoint``, its kernel and horizon; the MI settings from the mi stage's config)."""
    from pathlib import Path

    from lcew.config import from_mapping
    from lcew.kernels.adjacency import MiConfig
    from lcew.risk.warner import Warner, WarnerConfig
    from lcew.risk.warnings import WarningConfig

    warning = from_mapping(WarningConfig, {**warning_params, "kind": kind}, "warning")
    mi_cfg = from_mapping(MiConfig, OmegaConf.to_container(OmegaConf.load(mi_config_file))["mi"], "mi")
    predictor, kernel = None, "mi"
    if kind == "lcew":
        from lcew.models.training import load_predictor

        model = load_predictor(Path(checkpoint))
        kernel, horizon = model.hparams.kernel, int(model.hparams.horizon)
        predictor = lambda x, a, m: model(x, a, m)  # noqa: E731
    return Warner(WarnerConfig(obs_frames=obs_frames, horizon=horizon, kernel=kernel, mi=mi_cfg,
                               warning=warning), predictor)
