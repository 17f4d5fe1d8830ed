"""Optuna sweep of the predictor's hyper-parameters (conf/tune.yaml): persistent study (sqlite, or
a PostgreSQL URL for workers on several machines), median pruning on the validation loss, every
trial the `train` stage's function. ``--multirun worker=0,1,...`` runs workers of one study in
parallel (``hydra/launcher=cluster``: on a Ray cluster); the study is created once before they start.

Search-space keys under ``samples.`` (e.g. ``samples.obs_frames``, T_obs) or ``mi.`` (e.g.
``mi.window``, ``mi.k``) make a trial rebuild its samples and/or adjacency first with the
`extract` / `mi` stage functions (cached per value set under ``<out_dir>/upstream``)."""

from __future__ import annotations

from pathlib import Path

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from lcew.config import check_int
from lcew.errors import ConfigError
from lcew.io import prepare_storage, without_password
from lcew.pipeline import stages
from lcew.pipeline.extract import run as extract_run
from lcew.pipeline.mi import run as mi_run
from lcew.pipeline.tracking import stage_run
from lcew.pipeline.train import run as train_run


def _suggest(trial, name: str, spec: dict):
    kind = spec.get("type")
    if kind == "float":
        return trial.suggest_float(name, spec["low"], spec["high"], log=bool(spec.get("log", False)))
    if kind == "int":
        return trial.suggest_int(name, spec["low"], spec["high"], step=int(spec.get("step", 1)))
    if kind == "categorical":
        return trial.suggest_categorical(name, list(spec["choices"]))
    raise ConfigError(f"search_space.{name}.type", f"must be float, int or categorical, got {kind!r}")


#: search-space prefixes that belong to upstream stages: a trial with such values rebuilds the
#: samples (extract) and/or the adjacency (mi) it trains on, cached by their values
EXTRACT_KEYS = ("samples.",)
MI_KEYS = ("mi.",)


def _upstream(cfg: DictConfig, values: dict, base_overrides: list[str]) -> list[str]:
    """Rebuild the extraction / adjacency a trial needs; returns train overrides pointing at it."""
    import hashlib
    import json

    ex_vals = {k: v for k, v in values.items() if k.startswith(EXTRACT_KEYS)}
    mi_vals = {k: v for k, v in values.items() if k.startswith(MI_KEYS)}
    if not ex_vals and not mi_vals:
        return []
    key = hashlib.sha256(json.dumps([ex_vals, mi_vals], sort_keys=True).encode()).hexdigest()[:12]
    root = Path(cfg.out_dir) / "upstream" / key
    common = [
        f"tracking.store_dir={cfg.tracking.store_dir}",
        f"tracking.experiment_prefix={cfg.tracking.experiment_prefix}",
    ]
    train_cfg = stages.compose_stage("train", base_overrides)
    extracted = Path(train_cfg.extracted_dir)
    if ex_vals:
        extracted = root / "extracted"
        if not (extracted / "meta.json").exists():
            extract_run(
                stages.compose_stage(
                    "extract",
                    [f"{k}={v}" for k, v in ex_vals.items()]
                    + common
                    + [
                        f"out_dir={extracted}",
                        f"summary_file={root / 'extract_summary.json'}",
                        f"table1_file={root / 'table1.csv'}",
                        f"metrics_file={root / 'extract.json'}",
                        "figures.events=0",
                    ],
                )
            )
    adjacency = root / "adjacency.pt"
    if not adjacency.exists():
        mi_run(
            stages.compose_stage(
                "mi",
                [f"{k}={v}" for k, v in mi_vals.items()]
                + common
                + [
                    f"extracted_dir={extracted}",
                    f"out_file={adjacency}",
                    f"summary_file={root / 'mi_summary.json'}",
                    "figures.samples=0",
                    "progress=false",
                ],
            )
        )
    return [f"extracted_dir={extracted}", f"adjacency_file={adjacency}"]


def run(cfg: DictConfig):
    """The study, resumed from its storage; in MLflow one parent run per invocation with the
    trials as its child runs (named ``trial-N``) and the study's best logged on the parent."""
    import mlflow
    import optuna
    from optuna_integration import PyTorchLightningPruningCallback

    plain = stages.resolved(cfg)
    n_trials = check_int("n_trials", plain["n_trials"], minimum=1)
    for name, spec in plain["search_space"].items():
        if not isinstance(spec, dict) or spec.get("type") not in ("float", "int", "categorical"):
            raise ConfigError(f"search_space.{name}.type", "must be float, int or categorical")
    stages.compose_stage("train", plain["train_overrides"])  # a bad base cell fails here
    storage = plain["storage"]
    worker = check_int("worker", plain["worker"], minimum=0)
    create_study(storage, cfg.study_name)
    study = optuna.load_study(
        study_name=cfg.study_name,
        storage=storage,
        # workers of one study sample apart (the same seed would propose the same values)
        sampler=optuna.samplers.TPESampler(seed=cfg.sampler_seed + worker),
        pruner=optuna.pruners.MedianPruner(
            n_startup_trials=cfg.pruner.n_startup_trials, n_warmup_steps=cfg.pruner.n_warmup_steps
        ),
    )

    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "tune"),
        stage="tune",
        params=plain,
        run_name=f"study-{cfg.study_name}" + (f"-worker{worker}" if worker else ""),
        tags={"optuna.study": cfg.study_name, "optuna.storage": without_password(storage)},
    ) as parent:

        def objective(trial) -> float:
            values = {name: _suggest(trial, name, spec) for name, spec in plain["search_space"].items()}
            upstream = _upstream(cfg, values, plain["train_overrides"])
            train_values = {k: v for k, v in values.items() if not k.startswith(EXTRACT_KEYS + MI_KEYS)}
            overrides = [
                *plain["train_overrides"],
                *upstream,
                *(f"{k}={v}" for k, v in train_values.items()),
                f"out_dir={Path(cfg.out_dir) / f'trial{trial.number}'}",
                f"tracking.store_dir={cfg.tracking.store_dir}",
                f"tracking.experiment_prefix={cfg.tracking.experiment_prefix}",
                "resume=false",
                "progress=false",
            ]
            summary = train_run(
                stages.compose_stage("train", overrides),
                callbacks=[PyTorchLightningPruningCallback(trial, "val_loss")],
                experiment_stage="tune",
                run_name=f"trial-{trial.number}",
                tags={
                    "optuna.study": cfg.study_name,
                    "optuna.trial": str(trial.number),
                    "mlflow.parentRunId": parent.info.run_id,
                },
            )
            return summary["best_val_loss"]

        done = sum(t.state.is_finished() for t in study.trials)
        # n_trials is the study's, all workers together: each stops once the study has them
        # (workers that start a trial at the same moment can add one each beyond it)
        enough = optuna.study.MaxTrialsCallback(n_trials, states=None)
        study.optimize(
            objective, n_trials=max(0, n_trials - done), timeout=cfg.timeout_s, catch=(), callbacks=[enough]
        )
        states = [t.state.name for t in study.trials]
        mlflow.log_metrics(
            {
                "trials": len(states),
                "trials_complete": states.count("COMPLETE"),
                "trials_pruned": states.count("PRUNED"),
            }
        )
        if states.count("COMPLETE"):
            mlflow.log_metric("best_val_loss", study.best_value)
            mlflow.log_params({f"best.{k}": v for k, v in study.best_params.items()})
            mlflow.set_tag("optuna.best_trial", str(study.best_trial.number))
    return study


def create_study(storage: str, study_name: str) -> None:
    """The study in its storage, once: two workers creating a new study at the same moment
    crash one of them, so a multirun creates it before its workers start
    (:class:`CreateStudyCallback`) and a worker only loads it."""
    import optuna

    optuna.create_study(
        study_name=study_name, storage=prepare_storage(storage), load_if_exists=True, direction="minimize"
    )


class CreateStudyCallback(Callback):
    """Hydra callback of `tune` and `calibrate` (conf/tune.yaml, conf/calibrate.yaml): before a
    multirun's workers start, the launching process creates the storage's tables and, given a
    name, the study (cells creating them at once on a new PostgreSQL database crash: a unique
    violation in PostgreSQL's catalog, seen with two calibrate cells)."""

    def __init__(self, storage: str, study_name: str | None = None) -> None:
        self.storage, self.study_name = storage, study_name

    def on_multirun_start(self, config, **kwargs) -> None:
        if self.study_name:
            create_study(self.storage, self.study_name)
            return
        import optuna

        optuna.storages.get_storage(prepare_storage(self.storage))  # an RDB storage creates its tables


@stages.stage_main("tune")
def main(cfg: DictConfig) -> None:
    import logging

    study = run(cfg)
    log = logging.getLogger(__name__)
    for t in study.trials:
        log.info(
            "trial %d: %s%s %s",
            t.number,
            t.state.name,
            f" val loss {t.value:.4f}" if t.value is not None else "",
            t.params,
        )
    if any(t.value is not None for t in study.trials):
        log.info(
            "study %s: %d trials, best %.4f (trial %d) with %s",
            study.study_name,
            len(study.trials),
            study.best_value,
            study.best_trial.number,
            study.best_params,
        )


if __name__ == "__main__":
    main()
