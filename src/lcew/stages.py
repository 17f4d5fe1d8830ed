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
