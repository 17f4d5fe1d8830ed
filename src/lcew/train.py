"""Stage `train`: one model x horizon x seed cell.

``python -m lcew.train model=stgcnn_l horizon=30`` or, for the whole grid,
``python -m lcew.train --multirun model=stgcnn,stgcnn_l,stgcnn_mi horizon=15,20,30,40``
(``hydra/launcher=joblib`` runs the jobs in parallel; each job is its own MLflow run)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from lcew import stages
from lcew.config import check_int
from lcew.data.extraction import read_extraction_meta
from lcew.errors import ConfigError, DataError, require_upstream
from lcew.models.module import check_model_config
from lcew.models.training import train_cell


def validate(cfg: DictConfig) -> dict:
    """Every value training uses, checked before a folder or an MLflow run is touched."""

    plain = stages.resolved(cfg)
    check_model_config(plain["model"])
    values = {
        "horizon": check_int("horizon", plain["horizon"], minimum=1),
        "seed": check_int("seed", plain["seed"], minimum=0),
        "batch_size": check_int("batch_size", plain["batch_size"], minimum=1),
        "threads": check_int("threads", plain["threads"], minimum=0),
    }
    check_trainer_keys(plain["trainer"])
    check_int("trainer.max_epochs", plain["trainer"].get("max_epochs", 1), minimum=1)
    meta = read_extraction_meta(require_upstream(cfg.extracted_dir, "extract"))
    if values["horizon"] > meta.future_frames:
        raise ConfigError(
            "horizon",
            f"{values['horizon']} frames is longer than the extracted "
            f"futures ({meta.future_frames} frames, samples.future_frames)",
        )
    require_upstream(cfg.adjacency_file, "mi")
    check_training_split(Path(cfg.extracted_dir), meta)
    return values


def check_trainer_keys(trainer_cfg: dict) -> None:
    """``trainer.*`` goes to Lightning's Trainer as keyword arguments: a name it does not take
    (``+trainer.max_epoch=3``) is refused naming the nearest ones, before a run is made."""
    import difflib
    import inspect

    import lightning.pytorch as pl

    known = sorted(set(inspect.signature(pl.Trainer.__init__).parameters) - {"self", "logger", "callbacks"})
    for key in trainer_cfg:
        if key not in known:
            near = difflib.get_close_matches(key, known, n=3)
            hint = (
                f"did you mean {', '.join(near)}?"
                if near
                else f"Lightning's Trainer takes {', '.join(known)}"
            )
            raise ConfigError(f"trainer.{key}", f"not an argument of Lightning's Trainer; {hint}")


def check_training_split(extracted_dir: Path, meta) -> None:
    """Training needs train and validation samples: data extracted only for evaluation
    (``samples.test_share=1``) is refused with one line."""
    import pandas as pd

    split = pd.read_parquet(extracted_dir / "samples.parquet", columns=["split"])["split"]
    for name in ("train", "val"):
        if not (split == name).any():
            raise DataError(
                f"no {name} samples to train on ({len(split)} samples: samples.test_share="
                f"{meta.test_share:g}, samples.val_share={meta.val_share:g}); extract the data with a "
                "test share below 1 to train on it",
                file=str(extracted_dir / "samples.parquet"),
                field="samples.test_share",
            )


def run(
    cfg: DictConfig,
    callbacks: list | None = None,
    experiment_stage: str = "train",
    tags: dict[str, str] | None = None,
    run_name: str | None = None,
) -> dict:
    values = validate(cfg)
    plain = stages.resolved(cfg)
    return train_cell(
        model_cfg=plain["model"],
        horizon=values["horizon"],
        seed=values["seed"],
        batch_size=values["batch_size"],
        trainer_cfg=plain["trainer"],
        extracted_dir=Path(cfg.extracted_dir),
        adjacency_file=Path(cfg.adjacency_file),
        out_dir=Path(cfg.out_dir),
        resume=bool(cfg.resume),
        progress=bool(cfg.progress),
        store_dir=cfg.tracking.store_dir,
        experiment=stages.experiment_name(cfg, experiment_stage),
        params=plain,
        callbacks=callbacks,
        tags=tags,
        run_name=run_name,
        threads=values["threads"],
        identity=stages.cell_identity(
            plain,
            entry="lcew.train",
            inputs=(Path(cfg.extracted_dir), Path(cfg.adjacency_file)),
        ),
    )


@stages.stage_main("train")
def main(cfg: DictConfig) -> float:
    summary = run(cfg)
    return summary["best_val_loss"]


if __name__ == "__main__":
    main()
