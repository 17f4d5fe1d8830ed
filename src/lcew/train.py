"""Stage `train`: one model x horizon x seed cell.

``python -m lcew.train model=stgcnn_l horizon=30`` or, for the whole grid,
``python -m lcew.train --multirun model=stgcnn,stgcnn_l,stgcnn_mi horizon=15,20,30,40``
(``hydra/launcher=joblib`` runs the jobs in parallel; each job is its own MLflow run)."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from lcew import stages
from lcew.models.training import train_cell


def run(cfg: DictConfig, callbacks: list | None = None, experiment_stage: str = "train",
        tags: dict[str, str] | None = None) -> dict:
    plain = stages.resolved(cfg)
    return train_cell(model_cfg=plain["model"], horizon=int(cfg.horizon), seed=int(cfg.seed),
                      batch_size=int(cfg.batch_size), trainer_cfg=plain["trainer"],
                      extracted_dir=Path(cfg.extracted_dir), adjacency_file=Path(cfg.adjacency_file),
                      out_dir=Path(cfg.out_dir), resume=bool(cfg.resume), progress=bool(cfg.progress),
                      store_dir=cfg.tracking.store_dir,
                      experiment=stages.experiment_name(cfg, experiment_stage), params=plain,
                      callbacks=callbacks, tags=tags, threads=int(cfg.threads),
                      identity=stages.cell_identity(
                          plain, code=("models", "kernels", "data"),
                          inputs=(Path(cfg.extracted_dir), Path(cfg.adjacency_file))))


@hydra.main(version_base=stages.HYDRA_VERSION, config_path=stages.CONF_DIR, config_name="train")
def main(cfg: DictConfig) -> float:
    summary = run(cfg)
    return summary["best_val_loss"]


if __name__ == "__main__":
    main()
