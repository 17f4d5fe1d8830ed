"""`train`, `evaluate` and `tune` end to end on the short recording's samples (few epochs)."""

from __future__ import annotations

import json
from pathlib import Path

import lightning.pytorch as pl
import mlflow
import numpy as np
import pandas as pd
import pytest

from conftest import run_stage


def _train_overrides(adjacency, store, out_dir, prefix, extra=()):
    extracted_dir, adj_file, _ = adjacency
    return [
        f"extracted_dir={extracted_dir}",
        f"adjacency_file={adj_file}",
        f"out_dir={out_dir}",
        f"tracking.store_dir={store}",
        f"tracking.experiment_prefix={prefix}",
        "trainer.max_epochs=2",
        "progress=false",
        *extra,
    ]


@pytest.fixture(scope="module")
def trained(adjacency, mlflow_store, tmp_path_factory):
    """Three cells: STGCNN-MI (positions and displacements) and STGCNN at horizon 15, 2 epochs
    each."""
    from lcew.pipeline.stages import compose_stage
    from lcew.pipeline.train import run

    models = tmp_path_factory.mktemp("models")
    out = {}
    for model in ("stgcnn_mi", "stgcnn_mi_disp", "stgcnn"):
        cell = models / model / "h15" / "seed0"
        overrides = _train_overrides(
            adjacency, mlflow_store, cell, "test-train", [f"model={model}", "horizon=15"]
        )
        out[model] = run(compose_stage("train", overrides))
    return models, out


def test_train_writes_a_cell_and_one_mlflow_run_per_cell(trained):
    models, summaries = trained
    for model, summary in summaries.items():
        cell = models / model / "h15" / "seed0"
        assert (cell / "best.ckpt").exists() and (cell / "checkpoints" / "last.ckpt").exists()
        assert json.loads((cell / "train_summary.json").read_text())["model"] == model
        run = mlflow.get_run(summary["mlflow_run_id"])
        assert run.info.status == "FINISHED"
        assert run.data.tags["model"] == model and run.data.tags["horizon"] == "15"
        assert run.data.params["model.kernel"] == summary["kernel"]
        history = mlflow.MlflowClient().get_metric_history(run.info.run_id, "val_loss")
        assert len(history) == 2  # one per epoch
        arts = {a.path for a in mlflow.MlflowClient().list_artifacts(run.info.run_id)}
        assert "best.ckpt" in arts
        # the resolved config once (no Lightning copy of the model's hparams beside model.*)
        assert "model.hidden" in run.data.params and "hidden" not in run.data.params
        assert {"dvc.stage", "dvc.lock", "data.hash", "git.commit"} <= set(run.data.tags)
        assert not run.data.tags["git.commit"].endswith("-dirty") or _code_changed()
        assert {d.dataset.name for d in run.inputs.dataset_inputs} == {"samples", "adjacency"}


def _code_changed() -> bool:
    """Tracked files other than dvc.lock differ from HEAD (a developer's working tree)."""
    import subprocess

    return bool(
        subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)dvc.lock"],
            capture_output=True,
            text=True,
        ).stdout.strip()
    )


def test_same_seed_same_weights(trained, adjacency, mlflow_store, tmp_path, compose):
    import torch

    from lcew.pipeline.train import run

    models, _ = trained
    run(
        compose(
            "train",
            _train_overrides(
                adjacency, mlflow_store, tmp_path / "again", "test-train2", ["model=stgcnn_mi", "horizon=15"]
            ),
        )
    )
    a = torch.load(models / "stgcnn_mi" / "h15" / "seed0" / "best.ckpt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "again" / "best.ckpt", weights_only=True)["state_dict"]
    assert a.keys() == b.keys()
    assert [k for k in a if not torch.equal(a[k], b[k])] == []


class _Crash(pl.Callback):
    def on_train_epoch_end(self, trainer, module):
        if trainer.current_epoch == 2:
            raise RuntimeError("simulated crash")


class _CrashAtStart(pl.Callback):
    """A crash as the 3rd epoch begins (nothing of it logged yet)."""

    def on_train_epoch_start(self, trainer, module):
        if trainer.current_epoch == 2:
            raise RuntimeError("simulated crash")


def test_crash_is_failed_in_mlflow_and_the_rerun_resumes(adjacency, mlflow_store, tmp_path, compose):
    from lcew.errors import ConfigError
    from lcew.pipeline.train import run

    overrides = _train_overrides(
        adjacency,
        mlflow_store,
        tmp_path / "cell",
        "test-resume",
        ["model=stgcnn_l", "horizon=15", "trainer.max_epochs=4"],
    )
    with pytest.raises(RuntimeError, match="simulated crash"):
        run(compose("train", overrides), callbacks=[_Crash()])
    work = tmp_path / ".cell.training"  # the cell appears only when finished
    run_id = (work / "mlflow_run_id").read_text().strip()
    assert mlflow.get_run(run_id).info.status == "FAILED"
    assert (work / "checkpoints" / "last.ckpt").exists() and not (tmp_path / "cell").exists()
    summary = run(compose("train", overrides))
    assert summary["resumed"] and summary["epochs"] == 4
    assert summary["mlflow_run_id"] == run_id
    assert mlflow.get_run(run_id).info.status == "FINISHED"
    # a finished cell of the same config is not trained again
    before = (tmp_path / "cell" / "best.ckpt").read_bytes()
    again = run(compose("train", overrides))
    assert again == summary and (tmp_path / "cell" / "best.ckpt").read_bytes() == before
    # a run that fails (here a learning rate < 0) leaves the trained cell as it was
    with pytest.raises(ConfigError, match="model.lr"):  # refused before anything is written
        run(compose("train", overrides + ["model.lr=-1.0"]))
    assert (tmp_path / "cell" / "best.ckpt").read_bytes() == before
    assert json.loads((tmp_path / "cell" / "train_summary.json").read_text()) == summary
    # a changed config does not resume from the old cell
    changed = run(compose("train", overrides[:-1] + ["trainer.max_epochs=1"]))
    assert not changed["resumed"] and not work.exists()


def test_horizon_longer_than_the_data_is_refused(adjacency, mlflow_store, tmp_path, compose):
    from lcew.errors import ConfigError
    from lcew.pipeline.train import run

    with pytest.raises(ConfigError, match="longer than the extracted futures"):
        run(
            compose(
                "train",
                _train_overrides(adjacency, mlflow_store, tmp_path / "c", "test-long", ["horizon=41"]),
            )
        )


def test_evaluate_writes_table2_with_baselines(trained, adjacency, mlflow_store, tmp_path, compose):
    from lcew.pipeline.evaluate import run
    from lcew.pipeline.tracking import tracking_uri

    models, summaries = trained
    extracted_dir, adj_file, _ = adjacency
    client = mlflow.MlflowClient(tracking_uri(mlflow_store))
    trained_runs = {s["mlflow_run_id"]: client.get_run(s["mlflow_run_id"]).info for s in summaries.values()}
    flat = run(
        compose(
            "evaluate",
            [
                f"models_dir={models}",
                f"extracted_dir={extracted_dir}",
                f"adjacency_file={adj_file}",
                f"out_dir={tmp_path / 'table2'}",
                f"summary_file={tmp_path / 't2.json'}",
                f"metrics_file={tmp_path / 'headline.json'}",
                f"tracking.store_dir={mlflow_store}",
                "tracking.experiment_prefix=test-eval",
                "warning.horizon=15",
                f"warnings_file={tmp_path / 'warn.json'}",
                f"warning_curves_file={tmp_path / 'pr.csv'}",
            ],
        )
    )
    t2 = pd.read_csv(tmp_path / "table2" / "table2.csv")
    assert set(t2["model"]) == {"stgcnn_mi", "stgcnn_mi_disp", "stgcnn", "cv", "ca"}
    assert set(t2["vehicles"]) == {"all", "ego"}
    assert set(t2["metric"]) == {"ade", "fde", "rmse_x", "rmse_y"}
    assert (t2["mean"] > 0).all()
    md = (tmp_path / "table2" / "table2.md").read_text()
    assert "constant velocity" in md and "STGCNN-MI" in md and "**" in md
    assert json.loads((tmp_path / "t2.json").read_text()) == flat
    # the kernel claim's comparisons, each undecided with one seed whatever the difference
    verdicts = pd.read_csv(tmp_path / "table2" / "verdicts.csv")
    pairs = set(zip(verdicts["model"], verdicts["reference"]))
    assert {("stgcnn_mi", "stgcnn"), ("stgcnn_mi", "cv"), ("stgcnn_mi_disp", "stgcnn_mi")} <= pairs
    assert ("stgcnn_mi", "stgcnn_l") not in pairs  # STGCNN-L was not trained
    assert (verdicts["verdict"] == "undecided (one seed)").all() and (verdicts["seeds"] == 1).all()
    both = t2[(t2["vehicles"] == "all") & (t2["metric"] == "ade")].set_index("model")["mean"]
    row = verdicts[(verdicts["vehicles"] == "all") & (verdicts["metric"] == "ade")]
    row = row[(row["model"] == "stgcnn_mi") & (row["reference"] == "cv")].iloc[0]
    assert row["difference"] == pytest.approx(both["stgcnn_mi"] - both["cv"])
    assert "Verdicts" in md and "STGCNN-MI (displacements) − STGCNN-MI" in md
    # the predictors are logged as models of their training runs, which keep their own duration
    for run_id, before in trained_runs.items():
        after = client.get_run(run_id)
        assert after.info.end_time == before.end_time and after.info.status == "FINISHED"
        assert after.data.tags.get("lcew.logged_model")
    # offline warnings at the trained horizon: every warner decided on every test sample
    table = pd.read_csv(tmp_path / "table2" / "warnings.csv")
    ego = table[(table["level"] == "ego") & (table["stratum"] == "all")].set_index("warner")
    assert set(ego.index) == {
        "stgcnn_mi",
        "stgcnn_mi_disp",
        "stgcnn",
        "cv",
        "ttc",
        "always",
        "never",
        "random",
    }
    assert (table["horizon"] == 15).all()  # warnings.horizons (20, 30, 40) were not trained
    n_test = ego[["tp", "fp", "fn", "tn"]].sum(axis=1)
    assert n_test.nunique() == 1 and (n_test == ego["n"]).all()
    assert ego["positives"].nunique() == 1  # one truth for all warners
    # the truth is not degenerate: some samples have a new conflict within the horizon, some not
    assert 0 < ego["prevalence"].iloc[0] < 1
    pair = table[(table["level"] == "pair") & (table["stratum"] == "all")].set_index("warner")
    assert (pair["tn"] > 0).all() and (pair["positives"] > 0).all()
    graded = (
        {f"severity:{g}" for g in ("severe", "moderate", "mild")}
        | {
            "band:<10 m",
            "band:10-25 m",
            "band:>=25 m",
        }
        | {f"relevance:{r}" for r in ("direct", "near_indirect", "far_indirect")}
    )
    assert set(table["stratum"]) == {"all", "direct", "indirect_forward", "indirect_rear"} | graded
    by_grade = table[(table["level"] == "ego") & table["stratum"].str.startswith("severity:")]
    per_warner = by_grade.groupby("warner")["positives"].sum()
    assert (per_warner == ego.loc[per_warner.index, "positives"]).all()  # every true conflict graded once
    by_relevance = table[(table["level"] == "ego") & table["stratum"].str.startswith("relevance:")]
    per_warner = by_relevance.groupby("warner")["positives"].sum()
    assert (per_warner == ego.loc[per_warner.index, "positives"]).all()
    flat = json.loads((tmp_path / "warn.json").read_text())
    assert flat["h15/ttc/ego/all/tp"] == ego.loc["ttc", "tp"]
    # the trivial warners: always and never warning have MCC 0 (whatever F1 always warning
    # gets), random warns at STGCNN-MI's rate; a constant score ranks nothing (ROC AUC 0.5,
    # PR AUC = prevalence)
    assert ego.loc["always", "mcc"] == 0 and ego.loc["never", "mcc"] == 0
    assert ego.loc["always", "recall"] == 1 and ego.loc["never", "tp"] == 0
    assert ego.loc["always", "roc_auc"] == 0.5 and ego.loc["always", "pr_auc"] == pytest.approx(
        ego.loc["always", "prevalence"]
    )
    warned = lambda w: ego.loc[w, "tp"] + ego.loc[w, "fp"]  # noqa: E731
    n, p = ego.loc["random", "n"], warned("stgcnn_mi") / ego.loc["stgcnn_mi", "n"]
    assert abs(warned("random") - n * p) <= 4 * (n * p * (1 - p)) ** 0.5 + 1  # a Bernoulli(p) count
    # intervals by LC event around each warner's MCC, and paired comparisons with STGCNN-MI
    assert (ego["mcc_lo"] <= ego["mcc"] + 1e-9).all() and (ego["mcc"] <= ego["mcc_hi"] + 1e-9).all()
    comparisons = pd.read_csv(tmp_path / "table2" / "warnings_comparisons.csv")
    assert set(comparisons["reference"]) == {"stgcnn_mi"} and "cv" in set(comparisons["warner"])
    assert "## Offline warnings at F = 15" in (tmp_path / "table2" / "warnings.md").read_text()
    # the seed table: each predictor at its training seed (one here), the same MCC as the table's
    seeds = pd.read_csv(tmp_path / "table2" / "warnings_seeds.csv").set_index("warner")
    assert (
        set(seeds.index) == {"stgcnn_mi", "stgcnn_mi_disp", "stgcnn", "cv"}
        and seeds.loc["stgcnn", "seed"] == 0
    )
    for w in seeds.index:
        assert seeds.loc[w, "mcc"] == pytest.approx(ego.loc[w, "mcc"])
    over_seeds = pd.read_csv(tmp_path / "table2" / "warnings_seed_comparisons.csv").set_index("warner")
    assert (over_seeds["seeds"] == 1).all() and over_seeds[
        "mcc_seed_lo"
    ].isna().all()  # one seed: no t interval
    assert over_seeds.loc["cv", "mcc_difference"] == pytest.approx(
        ego.loc["stgcnn_mi", "mcc"] - ego.loc["cv", "mcc"]
    )
    # episodes: never warning has none and raises no false alarm, always warning misses no conflict
    episodes = pd.read_csv(tmp_path / "table2" / "warnings_episodes.csv").set_index("warner")
    assert (
        episodes.loc["never", "warning_episodes_per_lc"]
        == 0
        == episodes.loc["never", "false_alarms_per_hour"]
    )
    assert episodes.loc["always", "missed_conflict_episodes_per_lc"] == 0
    # plain driving (segments away from every lane change): scored for every warner, the same
    # truth for all; always warning raises the most false alarms there, never warning none
    assert (episodes["plain_segments"] > 0).all() and episodes["plain_conflict_share"].nunique() == 1
    assert (
        episodes.loc["never", "plain_false_alarms_per_hour"]
        == 0
        == episodes.loc["never", "plain_warned_share"]
    )
    assert episodes.loc["always", "plain_warned_share"] == 1
    assert (
        episodes["plain_false_alarms_per_hour"] <= episodes.loc["always", "plain_false_alarms_per_hour"]
    ).all()
    # the ego's own conflicts are a part of all of them
    assert (episodes["plain_direct_conflict_share"] <= episodes["plain_conflict_share"]).all()
    assert episodes.loc["always", "plain_direct_warned_share"] == 1
    plain = pd.read_csv(tmp_path / "table2" / "warnings_plain_per_sample.csv")
    assert (plain["event_id"] < 0).all() and set(plain["warner"]) == set(episodes.index)
    assert "plain_false_alarm_episodes_per_hour" in (tmp_path / "table2" / "warnings.md").read_text()
    # precision-recall points: a higher TTC threshold warns on a superset, so recall cannot drop
    pr = pd.read_csv(tmp_path / "pr.csv")
    ttc = pr[pr["warner"] == "ttc"].sort_values("value")
    assert len(ttc) == 5 and ttc["recall"].is_monotonic_increasing
    assert set(pr.loc[pr["warner"] == "cv", "value"]) == {0.0, 0.3, 0.6}
    # dvc's headline: ADE at the longest horizon trained, the ego-level Matthews correlation of the registered
    # predictor's warner (STGCNN-MI) and of the CV and TTC warners
    headline = json.loads((tmp_path / "headline.json").read_text())
    ade = {"ade15_mi", "ade15_mi_disp", "ade15_stgcnn", "ade15_cv"}
    assert set(headline) == ade | {"mcc_mi", "mcc_cv", "mcc_ttc"}
    assert headline["ade15_mi_disp"] == pytest.approx(both["stgcnn_mi_disp"], rel=1e-3)
    tp, fp, fn, tn = ego.loc["stgcnn_mi", ["tp", "fp", "fn", "tn"]].astype(float)
    expected = (tp * tn - fp * fn) / ((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn)) ** 0.5
    assert headline["mcc_mi"] == pytest.approx(expected, rel=1e-3, abs=1e-4)
    _registered_predictor_loads_back(models, adjacency, mlflow_store)


def _registered_predictor_loads_back(models, adjacency, store):
    """evaluate logged each cell as an MLflow model and registered STGCNN-MI at the warning
    horizon as lcew-stgcnn-mi@warning; the URI gives back the same checkpoint and predictions."""
    import torch

    from lcew.models.data import bucketed_batches, load_samples
    from lcew.models.predictor import load_predictor
    from lcew.pipeline.registry import example_batch, resolve_checkpoint
    from lcew.pipeline.tracking import tracking_uri

    uri = "models:/lcew-stgcnn-mi@warning"
    ckpt = resolve_checkpoint(uri, store)
    cell = models / "stgcnn_mi" / "h15" / "seed0" / "best.ckpt"
    assert ckpt.read_bytes() == cell.read_bytes()
    mlflow.set_tracking_uri(tracking_uri(store))
    pyfunc = mlflow.pyfunc.load_model(uri)
    assert set(pyfunc.metadata.get_input_schema().input_names()) == {"x", "a", "mask"}
    extracted_dir, adj_file, _ = adjacency
    test = load_samples(extracted_dir, adj_file, "mi", 15, splits=("test",))["test"]
    batch = example_batch(bucketed_batches(test, 2, seed=0)[-1])
    with torch.no_grad():
        expected = load_predictor(cell)(*(torch.as_tensor(batch[k]) for k in ("x", "a", "mask")))
    np.testing.assert_allclose(pyfunc.predict(batch), expected.numpy(), rtol=1e-6, atol=1e-6)
    # the model's environment is stated, pinned to what wrote it
    requirements = Path(mlflow.pyfunc.get_model_dependencies(uri)).read_text().split()
    assert f"torch=={torch.__version__}" in requirements and any(r.startswith("lcew==") for r in requirements)
    version = mlflow.MlflowClient().get_model_version_by_alias("lcew-stgcnn-mi", "warning")
    run = mlflow.get_run(version.run_id)
    assert run.data.tags["model"] == "stgcnn_mi" and run.data.tags["horizon"] == "15"
    with pytest.raises(Exception, match="cannot load models:/lcew-stgcnn-mi@nope"):
        resolve_checkpoint("models:/lcew-stgcnn-mi@nope", store)


def test_tune_study_persists_and_resumes(adjacency, mlflow_store, tmp_path, compose):
    import optuna

    from lcew.pipeline.tune import run

    extracted_dir, adj_file, _ = adjacency
    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    overrides = [
        f"storage={storage}",
        "study_name=t",
        f"out_dir={tmp_path / 'trials'}",
        f"tracking.store_dir={mlflow_store}",
        "tracking.experiment_prefix=test-tune",
        "train_overrides=['model=stgcnn_mi','horizon=15','trainer.max_epochs=2',"
        f"'extracted_dir={extracted_dir}','adjacency_file={adj_file}']",
    ]
    run(compose("tune", overrides + ["n_trials=2"]))
    study = optuna.load_study(study_name="t", storage=storage)
    assert len(study.trials) == 2
    first = [t.params for t in study.trials]
    run(compose("tune", overrides + ["n_trials=3"]))  # resumes: one more trial
    study = optuna.load_study(study_name="t", storage=storage)
    assert len(study.trials) == 3 and [t.params for t in study.trials[:2]] == first
    runs = mlflow.search_runs(experiment_names=["test-tune/tune"], output_format="list")
    trials = [r for r in runs if "optuna.trial" in r.data.tags]
    studies = [r for r in runs if "optuna.trial" not in r.data.tags]  # one per invocation
    assert len(trials) == 3 and all(r.data.tags["optuna.study"] == "t" for r in runs)
    assert len(studies) == 2


def test_tune_rebuilds_adjacency_for_upstream_parameters(
    adjacency, extracted, mlflow_store, tmp_path, compose
):
    """A search space with mi.k recomputes the adjacency per value (cached) and trains on it."""
    import optuna

    from lcew.pipeline.tune import run

    extracted_dir, adj_file, _ = adjacency
    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    run(
        compose(
            "tune",
            [
                f"storage={storage}",
                "study_name=up",
                f"out_dir={tmp_path / 'trials'}",
                "n_trials=2",
                f"tracking.store_dir={mlflow_store}",
                "tracking.experiment_prefix=test-tune-up",
                "~search_space",
                "+search_space={mi.k: {type: categorical, choices: [2]}, "
                "model.lr: {type: float, low: 0.005, high: 0.01}}",
                "train_overrides=['model=stgcnn_mi','horizon=15','trainer.max_epochs=1',"
                f"'extracted_dir={extracted_dir}','adjacency_file={adj_file}']",
            ],
        )
    )
    study = optuna.load_study(study_name="up", storage=storage)
    assert [t.params["mi.k"] for t in study.trials] == [2, 2]
    built = list((tmp_path / "trials" / "upstream").glob("*/adjacency.pt"))
    assert len(built) == 1  # one value set, built once
    from lcew.kernels.precompute import load

    assert not np.array_equal(
        np.concatenate([a.ravel() for a in load(built[0]).values["mi"]]),
        np.concatenate([a.ravel() for a in load(adj_file).values["mi"]]),
    )


def test_a_stage_stopped_with_sigterm_is_killed_and_leaves_no_partial_output(mlflow_store, tmp_path):
    """DVC and schedulers stop a stage with SIGTERM: the run must not stay RUNNING (it ends
    KILLED, saying why), and the atomic output's temporary directory must go."""
    import signal
    import subprocess
    import sys
    import time

    import mlflow

    script = f"""
import time
from pathlib import Path
from lcew.io import atomic_dir
from lcew.pipeline.tracking import stage_run
with stage_run({str(mlflow_store)!r}, "test-sigterm/stage", stage="stage", params={{}}):
    with atomic_dir(Path({str(tmp_path / "out")!r})) as tmp:
        (tmp / "half.txt").write_text("half")
        print("ready", flush=True)
        time.sleep(60)
"""
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    assert proc.wait(timeout=30) == 128 + signal.SIGTERM and time.monotonic() - t0 < 20
    assert list(tmp_path.iterdir()) == []  # neither out/ nor .out.tmp-*
    runs = mlflow.search_runs(experiment_names=["test-sigterm/stage"], output_format="list")
    assert [r.info.status for r in runs] == ["KILLED"]
    assert runs[0].data.tags["lcew.interrupted"] == "interrupted by SIGTERM"


def test_readme_tune_command_runs_trials_as_children_of_one_study_run(adjacency, mlflow_store, tmp_path):
    """`lcew-tune n_trials=...` as the README types it (inside its own Hydra app),
    from a checkout whose data/ holds the extraction and adjacency, with a tiny budget."""

    import optuna

    from lcew.pipeline.tracking import tracking_uri

    extracted_dir, adj_file, _ = adjacency
    (tmp_path / "data" / "extracted").mkdir(parents=True)
    (tmp_path / "data" / "adjacency" / "sumo_merge").mkdir(parents=True)
    (tmp_path / "data" / "extracted" / "sumo_merge").symlink_to(extracted_dir)
    (tmp_path / "data" / "adjacency" / "sumo_merge" / "adjacency.pt").symlink_to(adj_file)
    import shlex

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    typed = next(
        line.split("  #")[0] for line in readme.splitlines() if line.startswith('lcew-tune n_trials=2 "')
    )
    words = shlex.split(typed)  # as the shell hands them over: the list override in one word
    assert words[:2] == ["lcew-tune", "n_trials=2"] and words[2].startswith("train_overrides=[")
    done = run_stage(
        "tune",
        *words[1:],
        f"tracking.store_dir={mlflow_store}",
        "tracking.experiment_prefix=test-readme-tune",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "GlobalHydra" not in done.stderr
    study = optuna.load_study(
        study_name="stgcnn_mi_h20", storage=f"sqlite:///{tmp_path / 'optuna' / 'studies.db'}"
    )
    assert [t.state.name for t in study.trials] == ["COMPLETE", "COMPLETE"]
    assert "best" in (done.stdout + done.stderr)
    client = mlflow.MlflowClient(tracking_uri(mlflow_store))
    exp = client.get_experiment_by_name("test-readme-tune/tune")
    runs = client.search_runs([exp.experiment_id])
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in runs if "mlflow.parentRunId" in r.data.tags]
    assert len(parents) == 1 and parents[0].info.run_name == "study-stgcnn_mi_h20"
    assert sorted(r.info.run_name for r in children) == ["trial-0", "trial-1"]
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parents[0].info.run_id}
    assert parents[0].data.metrics["best_val_loss"] == pytest.approx(study.best_value)
    _dashboard_serves(tmp_path / "optuna" / "studies.db", "stgcnn_mi_h20")


def _dashboard_serves(db, study_name: str) -> None:
    """`make dashboard` (the README's command) serves the study over HTTP on 127.0.0.1."""
    import json
    import socket
    import subprocess
    import time
    import urllib.request
    from pathlib import Path

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen(
        ["make", "-s", "dashboard", f"DASHBOARD_STORAGE=sqlite:///{db}", f"DASHBOARD_PORT={port}"],
        cwd=repo,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline, body = time.monotonic() + 60, None
        while time.monotonic() < deadline and body is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies", timeout=5) as r:
                    body = json.loads(r.read())
            except OSError:
                assert proc.poll() is None, proc.stderr.read()
                time.sleep(0.5)
        assert body is not None, "the dashboard did not answer within 60 s"
        assert [s["study_name"] for s in body["study_summaries"]] == [study_name]
    finally:
        import os
        import signal

        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)


def test_readme_simulate_with_a_registered_predictor(trained, adjacency, mlflow_store, tmp_path):
    """The README's `lcew-simulate warning=lcew ... checkpoint=models:/lcew-stgcnn-mi@warning`
    in a subprocess (a short run), after the predictor was published as `evaluate` does."""

    from lcew.pipeline.registry import publish_predictors

    models, _ = trained
    extracted_dir, adj_file, _ = adjacency
    publish_predictors(
        models,
        extracted_dir,
        adj_file,
        store_dir=mlflow_store,
        register_model="stgcnn_mi",
        register_horizon=15,
        name="lcew-stgcnn-mi",
        alias="warning",
    )
    done = run_stage(
        "simulate",
        "warning=lcew",
        "penetration=0.15",
        "seed=2",
        "checkpoint=models:/lcew-stgcnn-mi@warning",
        "warning.horizon=15",
        f"extracted_dir={extracted_dir}",
        f"tracking.store_dir={mlflow_store}",
        "tracking.experiment_prefix=test-registry",
        "sim.warmup_min=0.3",
        "closed_loop.measured_min=0.5",
        f"out_dir={tmp_path / 'cell'}",
        "progress=false",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "cell" / "summary.json").read_text())
    assert summary["warning"] == "lcew" and summary["wall_warner_s"] > 0  # the warner ran


def test_a_resumed_run_goes_on_from_its_last_epoch_and_equals_an_uninterrupted_one(
    adjacency, mlflow_store, tmp_path, compose
):
    """Resume used the best epoch's checkpoint (last.ckpt was written only on improvement) and a
    shuffle generator restarted from the seed: replayed epochs, logged twice, another result.
    Now: the same weights bit for bit, every epoch logged once."""
    import torch

    from lcew.pipeline.tracking import tracking_uri
    from lcew.pipeline.train import run

    def overrides(cell):
        return _train_overrides(
            adjacency,
            mlflow_store,
            cell,
            "test-exact-resume",
            ["model=stgcnn_l", "horizon=15", "trainer.max_epochs=5"],
        )

    straight = run(compose("train", overrides(tmp_path / "straight")))
    with pytest.raises(RuntimeError, match="simulated crash"):
        run(compose("train", overrides(tmp_path / "resumed")), callbacks=[_CrashAtStart()])
    resumed = run(compose("train", overrides(tmp_path / "resumed")))
    assert resumed["resumed"] and resumed["epochs"] == straight["epochs"]
    client = mlflow.MlflowClient(tracking_uri(mlflow_store))
    history = {
        name: [(m.step, m.value) for m in client.get_metric_history(s["mlflow_run_id"], "val_loss")]
        for name, s in (("straight", straight), ("resumed", resumed))
    }
    steps = [step for step, _ in history["resumed"]]
    assert len(steps) == len(set(steps)) == 5  # each epoch once, none replayed
    assert sorted(history["resumed"]) == sorted(history["straight"]), history
    a, b = (
        torch.load(tmp_path / c / "best.ckpt", weights_only=True)["state_dict"]
        for c in ("straight", "resumed")
    )
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert resumed["best_val_loss"] == straight["best_val_loss"]
