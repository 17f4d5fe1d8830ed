"""The benchmark commands of docs/benchmarks.md run as scripts (subprocess, small sizes, output to a
temporary file) and write the figures its table quotes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> None:
    done = subprocess.run(
        [sys.executable, f"benchmarks/{script}", *args], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]


def test_bench_mi_writes_ratios_and_equal_values(tmp_path):
    out = tmp_path / "mi.json"
    _run("bench_mi.py", "--vehicles", "6", "--steps", "2", "--repeats", "3", "--out", str(out))
    r = json.loads(out.read_text())
    assert r["max_abs_difference_vs_sklearn_nats"] < 1e-10
    assert r["max_abs_difference_numba_vs_numpy_nats"] < 1e-10
    assert r["ratio_vs_sklearn_loop"] > 1 and set(r["newest_step_latency"]) == {"10", "20", "40", "80"}
    assert r["distance_reuse"]["max_abs_difference"] == 0.0 and "newest_step_ratio_40" in r["distance_reuse"]


def test_bench_metrics_times_the_compiled_leader_search_against_its_oracle(tmp_path):
    out = tmp_path / "metrics.json"
    _run(
        "bench_metrics.py",
        "--warmup-min",
        "0.5",
        "--measured-min",
        "0.5",
        "--repeats",
        "1",
        "--out",
        str(out),
    )
    r = json.loads(out.read_text())
    assert r["identical"] is True and r["steps"] == 300 and r["vehicle_steps"] > 300
    assert r["compiled_s"] > 0 and r["numpy_s"] > 0


def test_bench_statistics_times_both_replacements_against_their_libraries(tmp_path):
    out = tmp_path / "statistics.json"
    _run("bench_statistics.py", "--samples", "120", "--resamples", "30", "--fits", "12", "--out", str(out))
    r = json.loads(out.read_text())
    assert r["ranking"]["max_abs_difference"] < 1e-12 and r["ranking"]["resamples"] == 30
    assert r["gpd"]["identical_fits"] == 12
    assert r["ranking"]["sklearn_s"] > 0 and r["gpd"]["scipy_fit_s"] > 0


def test_bench_risk_writes_verdict_agreement_and_latency_breakdown(tmp_path):
    out = tmp_path / "risk.json"
    _run("bench_risk.py", "--pairs", "3000", "--steps", "20", "--curve-steps", "5", "--out", str(out))
    r = json.loads(out.read_text())
    assert r["obb"]["numba_agreement"] == 1.0 and r["obb"]["numpy_agreement"] == 1.0
    step = r["warner_step_40"]
    assert step["roi_size"] == 40 and step["p99_ms"] >= step["p50_ms"] > 0
    assert set(step["breakdown_p50_ms"]) == {"mi", "model", "obb_and_decision", "bookkeeping"}
    assert [c["roi_size"] for c in r["warner_curve"]] == [10, 20, 40, 44, 47, 60, 80]
    # the eager model's step beside the traced one's, in the same process, and their ratio
    eager = r["warner_step_40_eager_model"]
    assert eager["roi_size"] == 40 and set(eager["breakdown_p50_ms"]) == set(step["breakdown_p50_ms"])
    ratio = eager["breakdown_p50_ms"]["model"] / step["breakdown_p50_ms"]["model"]
    assert r["traced_model_speedup"] == pytest.approx(ratio, abs=0.01)
    # the skipped pairs change no verdict; in a congested 80-vehicle ROI most are out of reach
    assert all(s["identical_hits"] for s in r["pair_skip"])
    assert r["pair_skip"][-1]["pairs_tested"] < r["pair_skip"][-1]["pairs"] / 2
    assert [b["egos"] for b in r["decide_batch"]] == [11, 21]
    assert all(b["identical_decisions"] for b in r["decide_batch"])
    # egos of a queue share pairs: each distinct one tested once, the same conflicts
    assert [b["egos"] for b in r["shared_pairs"]] == [11, 21]
    assert all(b["identical_conflicts"] and b["distinct_pairs"] < b["pairs"] for b in r["shared_pairs"])


def test_bench_map_sets_up_a_real_format_map_and_keeps_lanes_without_the_prefilter(tmp_path):
    out = tmp_path / "map.json"
    _run("bench_map.py", "--lanes", "2", "--sections", "6", "--rows", "2000", "--out", str(out))
    r = json.loads(out.read_text())
    # 2 carriageways x 2 lanes x 6 sections + 1 taper; the script checks that indexing
    # without the R-tree prefilter gives the same lanes
    assert r["lanelets"] == 25 and r["setup_total_s"] >= r["lanelet2_load_s"] > 0
    assert r["one_road_model_without_rtree_s"] > 0 and r["target_s"] == 2.0


@pytest.mark.slow  # minutes: Ray starts three times
@pytest.mark.skipif(os.geteuid() != 0, reason="a network namespace of its own needs root")
def test_bench_launchers_reports_both_launchers_and_the_scale_out(tmp_path):
    out = tmp_path / "launchers.json"
    _run("bench_launchers.py", "--long-s", "2", "--cells", "2", "--out", str(out))
    r = json.loads(out.read_text())
    assert r["joblib"]["short_ms_per_cell"] > 0 and r["ray"]["short_ms_per_cell"] > 0
    assert r["ray"]["long_grid_s"] >= 2.0 and r["joblib"]["long_grid_s"] >= 2.0  # the cells' own 2 s
    assert r["scale_out"]["one_node_s"] >= 2 * r["scale_out"]["cell_s"]  # 4 cells on 1 CPU: 2 rounds at least
