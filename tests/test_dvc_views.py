"""What a user sees of the pipeline's numbers through DVC itself (real `dvc` commands in a
git repository holding the project's dvc.yaml, params and conf/): the headline metrics files
load, and `dvc metrics diff` / `dvc exp show --only-changed` fit a 200-column terminal even
when every headline number changed. The summaries fed to the headline functions have the key
sets the stages write (every model x horizon x population x metric of Table 2, every warner x
level x stratum x field of the warnings table, every comparison of Table 3)."""

from __future__ import annotations

import itertools
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, readme_commands
from lcew.io import write_json
from lcew.pipeline import headline
from lcew.risk.warning_scores import matthews

TERMINAL = 200
DVC = str(Path(sys.executable).with_name("dvc"))


def _summaries(scale: float) -> dict[str, dict]:
    """Every summary a headline is drawn from, values with all their digits."""
    x = lambda i: scale * (1.0 + i / 7.0) / 3.0  # noqa: E731
    models = ("stgcnn", "stgcnn_l", "stgcnn_mi", "cv", "ca")
    t2_keys = itertools.product(models, (15, 20, 30, 40), ("all", "ego"), ("ade", "fde", "rmse_x", "rmse_y"))
    table2 = {f"{m}/h{h}/{v}/{k}": x(i) for i, (m, h, v, k) in enumerate(t2_keys)}
    fields = ("prevalence", "mcc", "precision", "recall", "f1", "lead_time_s_mean", "tp", "fp", "fn", "tn")
    w_keys = itertools.product(
        ("h20", "h30", "h40"),
        ("stgcnn", "stgcnn_l", "stgcnn_mi", "cv", "ttc", "always", "never", "random"),
        ("ego", "pair"),
        ("all", "direct", "indirect_forward", "indirect_rear"),
        fields,
    )
    counts = {"tp": 101, "fp": 10, "fn": 74, "tn": 43}  # a confusion table's cells are counts
    warnings = {
        "/".join(k): round(counts[k[-1]] * scale) + i % 5 if k[-1] in counts else x(i)
        for i, k in enumerate(w_keys)
    }
    comparisons = ("lcew_minus_none", "ttc_minus_none", "placebo_minus_none", "lcew_minus_placebo")
    t3_keys = itertools.product((0.05, 0.15, 0.25), comparisons)
    table3 = {f"p{p}/{c}": -40 * x(i) for i, (p, c) in enumerate(t3_keys)}
    table3.update({f"p{p}/throughput_{m}": 600 * scale for p in (0.05, 0.15, 0.25) for m in ("none", "lcew")})
    record = {"vehicles": round(3857 * scale), "lane_changes_mainline": round(421 * scale), "rows": 5546224}
    extract = {"lc_events": round(215 * scale), "samples": round(1243 * scale), "roi_size_mean": 52.757}
    return {
        "metrics/record.json": headline.pick(record, headline.RECORD),
        "metrics/sumo_merge/extract.json": headline.pick(extract, headline.EXTRACT),
        "metrics/sumo_merge/evaluate.json": headline.evaluation(
            table2, warnings, warner="stgcnn_mi", horizon=20
        ),
        "metrics/table3.json": headline.table3(table3),
    }


def readme_view_commands() -> list[str]:
    """The README's `dvc metrics ...` / `dvc exp show ...` lines, comments cut."""
    return readme_commands("dvc metrics", "dvc exp show")


def _dvc(repo: Path, *args: str) -> str:
    done = subprocess.run(
        [DVC, *args],
        cwd=repo,
        capture_output=True,
        text=True,
        env={**os.environ, "COLUMNS": str(TERMINAL), "DVC_NO_ANALYTICS": "1"},
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "failed to load" not in done.stdout + done.stderr, done.stdout + done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    """A git + DVC repository with the project's pipeline definition and a committed baseline."""
    repo = tmp_path_factory.mktemp("dvc_views")
    for name in ("dvc.yaml", "params.yaml"):
        shutil.copy(REPO / name, repo / name)
    shutil.copytree(REPO / "conf", repo / "conf")
    git = lambda *a: subprocess.run(["git", *a], cwd=repo, check=True, capture_output=True)  # noqa: E731
    git("init", "-q")
    git("config", "user.email", "test@lcew")
    git("config", "user.name", "test")
    subprocess.run([DVC, "init", "-q"], cwd=repo, check=True)
    for path, values in _summaries(1.0).items():
        write_json(repo / path, values)
    git("add", "-A")
    git("commit", "-qm", "baseline")
    return repo


def test_every_declared_metrics_file_is_a_headline_that_loads(repo):
    stages = __import__("yaml").safe_load((REPO / "dvc.yaml").read_text())["stages"]
    declared = {next(iter(m)) for s in stages.values() for m in s.get("metrics", [])}
    assert declared == set(_summaries(1.0))  # the headline files, and only they, are DVC metrics
    shown = _dvc(repo, "metrics", "show")
    widths = [len(line) for line in shown.splitlines()]
    assert max(widths) < 300, shown  # was one 10,130-character line per file
    for values in _summaries(1.0).values():
        assert all(len(str(v)) <= 7 for v in values.values()), values  # 4 significant digits


def test_metrics_diff_and_only_changed_experiments_fit_a_terminal(repo):
    for path, values in _summaries(1.1037).items():  # every headline number changes
        write_json(repo / path, values)
    record = repo / "conf" / "record.yaml"
    record.write_text(record.read_text().replace("duration_min: 30.0", "duration_min: 20.0"))
    names = {k for values in _summaries(1.0).values() for k in values}
    commands = readme_view_commands()
    assert sorted(commands) == ["dvc exp show --only-changed", "dvc metrics diff"]
    for command in commands:  # as the README shows them
        shown = _dvc(repo, *shlex.split(command)[1:])
        assert max(len(line) for line in shown.splitlines()) <= TERMINAL, shown
        assert names <= set(shown.split()) and "…" not in shown, shown
    assert "record.duration_min" in shown  # the changed parameter beside the numbers


def test_the_headline_rounds_and_drops_what_dvc_cannot_show():
    values = {"a": 0.123456789, "b": float("nan"), "c": True, "d": 12.0}
    assert headline.pick(values, {"x": "a", "y": "b", "z": "c", "w": "d", "v": "e"}) == {"x": 0.1235, "w": 12}
    values = {"p0.05/lcew_minus_none": -1.5, "p0.25/lcew_minus_none": 2.25, "p0.25/ttc_minus_none": 9.0}
    assert headline.table3(values) == {"lcew-none_p05": -1.5, "lcew-none_p25": 2.25}
    summary = json.loads(json.dumps(_summaries(1.0)["metrics/sumo_merge/evaluate.json"]))
    assert set(summary) == {"ade40_stgcnn", "ade40_l", "ade40_mi", "ade40_cv", "mcc_mi", "mcc_cv", "mcc_ttc"}


def test_the_warning_headline_is_one_a_trivial_warner_cannot_win():
    # default data's ego level: 175 positives of 228 (prevalence 0.77); always warning has
    # F1 0.87, above every model (0.67-0.71), and Matthews correlation 0
    assert matthews(tp=175, fp=53, fn=0, tn=0) == 0.0
    assert matthews(tp=0, fp=0, fn=175, tn=53) == 0.0
    assert matthews(tp=175, fp=0, fn=0, tn=53) == pytest.approx(1.0)
    assert matthews(tp=101, fp=10, fn=74, tn=43) > 0.2  # STGCNN-MI's row of that run
