"""Grids on Ray (``hydra/launcher=cluster``) vs joblib: what a cell costs beyond its own work, for
short cells and for long ones, and the scale-out of a grid of equal CPU-bound cells over two Ray
nodes on loopback (1 CPU each) against one.

    python benchmarks/bench_launchers.py [--long-s 60] [--cells 8] [--out benchmarks/results/launchers.json]

The cells are a stand-in Hydra app (sleep, or a busy loop for the scale-out), so that the numbers
are the launchers' own. Everything runs in a network namespace of its own (root: Ray binds every
interface it has, and there it has only loopback)."""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

APP = """
import time, hydra

@hydra.main(version_base="1.3", config_path="conf", config_name="bench")
def main(cfg):
    start = time.perf_counter()
    if cfg.busy:
        while time.perf_counter() - start < cfg.seconds:
            pass
    else:
        time.sleep(cfg.seconds)

if __name__ == "__main__":
    main()
"""


def _grid(folder: Path, launcher: list[str], cells: int, seconds: float, busy: bool = False) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, str(folder / "app.py"), "--multirun", *launcher, f"seconds={seconds}",
         f"busy={str(busy).lower()}", f"cell=range(0,{cells})", f"hydra.sweep.dir={folder / 'sweeps'}"],
        cwd=folder, check=True, capture_output=True, text=True,
    )  # fmt: skip
    return time.perf_counter() - start


def _ray(*args: str, env: dict) -> None:
    subprocess.run(
        [sys.executable, "-m", "ray.scripts.scripts", *args], check=True, capture_output=True, env=env
    )


def _stop_ray(netns: str) -> None:
    """The namespace's Ray, by its processes (``ray stop`` would stop every Ray on the machine)."""
    pids = subprocess.run(["ip", "netns", "pids", netns], capture_output=True, text=True).stdout.split()
    for pid in {int(p) for p in pids} - {os.getpid()}:
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
    time.sleep(1.0)


def inside(long_s: float, cells: int, netns: str) -> dict:
    """The measurements, run inside the namespace."""
    folder = Path(tempfile.mkdtemp(prefix="bench-launchers-"))
    (folder / "conf" / "hydra" / "launcher").mkdir(parents=True)
    shutil.copy(REPO / "conf" / "hydra" / "launcher" / "cluster.yaml", folder / "conf" / "hydra" / "launcher")
    (folder / "conf" / "bench.yaml").write_text("seconds: 0.0\nbusy: false\ncell: 0\n")
    (folder / "app.py").write_text(APP)
    token = folder / "ray_token"
    token.write_text(os.urandom(32).hex())
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0"}
    os.environ.update(env)
    temp = f"/tmp/bench-ray-{os.getpid()}"
    head = ["start", "--head", "--port", "6399", "--include-dashboard", "false", "--temp-dir", temp]
    joblib = ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]
    ray = ["hydra/launcher=cluster"]
    os.environ["RAY_ADDRESS"] = "127.0.0.1:6399"
    out: dict = {"cells": cells, "long_s": long_s}
    try:
        _ray(*head, "--num-cpus", "2", env=env)
        for name, launcher in (("joblib", joblib), ("ray", ray)):
            short = _grid(folder, launcher, cells, 0.0)
            long = _grid(folder, launcher, 2, long_s)
            out[name] = {
                "short_grid_s": short,
                "short_ms_per_cell": 1000 * short / cells,  # start-up included
                "long_grid_s": long,
                "long_overhead_s": long - long_s,  # 2 cells on 2 slots: ideal = one cell's time
            }
        _stop_ray(netns)
        # scale-out: the same 4 busy cells on one 1-CPU node, then on two
        _ray(*head, "--num-cpus", "1", env=env)
        busy_s, n = 10.0, 4
        one = _grid(folder, ray, n, busy_s, busy=True)
        _ray("start", "--address", "127.0.0.1:6399", "--num-cpus", "1", "--temp-dir", temp, env=env)
        time.sleep(3.0)
        two = _grid(folder, ray, n, busy_s, busy=True)
        out["scale_out"] = {
            "cells": n,
            "cell_s": busy_s,
            "one_node_s": one,
            "two_nodes_s": two,
            "ratio": two / one,
        }
    finally:
        _stop_ray(netns)
        shutil.rmtree(folder, ignore_errors=True)
        shutil.rmtree(temp, ignore_errors=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--long-s", type=float, default=60.0)
    parser.add_argument("--cells", type=int, default=8)
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "launchers.json")
    parser.add_argument("--inside", help=argparse.SUPPRESS)  # the namespace it runs in
    ns = parser.parse_args()
    if ns.inside:
        print(json.dumps(inside(ns.long_s, ns.cells, ns.inside)))
        return
    if os.geteuid() != 0:
        sys.exit("bench_launchers needs root (a network namespace of its own)")
    netns = f"lcew-bench-{os.getpid()}"
    subprocess.run(["ip", "netns", "add", netns], check=True)
    try:
        subprocess.run(["ip", "netns", "exec", netns, "ip", "link", "set", "lo", "up"], check=True)
        done = subprocess.run(
            ["ip", "netns", "exec", netns, sys.executable, __file__, "--inside", netns,
             "--long-s", str(ns.long_s), "--cells", str(ns.cells)],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
    finally:
        pids = subprocess.run(["ip", "netns", "pids", netns], capture_output=True, text=True).stdout.split()
        for pid in pids:
            subprocess.run(["kill", "-9", pid], capture_output=True)
        subprocess.run(["ip", "netns", "del", netns], capture_output=True)
    r = json.loads(done.stdout.strip().splitlines()[-1])
    r["ray_vs_joblib_short"] = r["ray"]["short_ms_per_cell"] / r["joblib"]["short_ms_per_cell"]
    ns.out.parent.mkdir(parents=True, exist_ok=True)
    ns.out.write_text(json.dumps(r, indent=1))
    print(f"Grids on 2 slots of this machine ({os.cpu_count()} cores), the stand-in cell's own time excluded")
    print(f"{'launcher':8} {'short: ms/cell':>15} {'long: s beyond ' + str(int(r['long_s'])) + ' s':>22}")
    for name in ("joblib", "ray"):
        print(f"{name:8} {r[name]['short_ms_per_cell']:15.0f} {r[name]['long_overhead_s']:22.1f}")
    print(
        f"ray / joblib per short cell: {r['ray']['short_ms_per_cell'] / r['joblib']['short_ms_per_cell']:.2f}"
    )
    s = r["scale_out"]
    ideal = math.ceil(s["cells"] / 2) / s["cells"]
    print(
        f"scale-out, {s['cells']} busy cells of {s['cell_s']:.0f} s: 1 node x 1 CPU {s['one_node_s']:.1f} s, "
        f"2 nodes x 1 CPU {s['two_nodes_s']:.1f} s: ratio {s['ratio']:.2f} (ideal {ideal:.2f})"
    )


if __name__ == "__main__":
    main()
