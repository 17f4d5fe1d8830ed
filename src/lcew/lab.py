"""A lab on one machine, for tests and trials of the cluster set-up (README "On a cluster"):
PostgreSQL (databases for MLflow and Optuna), ``mlflow server`` with its artifact proxy and a
Ray head, all in a network namespace of their own that has nothing but loopback.

    python -m lcew.lab up                 # make lab-up
    python -m lcew.lab exec -- CMD ...    # CMD inside the lab, its addresses in the environment
    python -m lcew.lab down               # make lab-down

Why a namespace: Ray replaces a loopback ``--node-ip-address`` by the machine's address and
binds its servers on every interface (Ray 2.61, docs/decisions.md "Scale-out"); inside a
namespace whose only interface is ``lo`` every service can only listen on loopback, which
``up`` checks. Its processes are exactly the namespace's, so ``down`` stops exactly those (``ray
stop`` would stop every Ray on the machine). Creating a namespace needs root (CI runs as root).
The lab's data stays after ``down`` and ``up`` reuses it: artifacts, logs and the Ray token in
``.lab/`` (or ``LCEW_LAB_DIR``), PostgreSQL's cluster in ``/var/tmp/lcew-lab-<tag>/`` (its
account cannot enter a home folder).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from lcew.errors import LcewError

PG_BIN = Path(os.environ.get("LCEW_PG_BIN", "/usr/lib/postgresql/15/bin"))
PG_USER = "postgres"  # the system account PostgreSQL runs as (it refuses root)
PORTS = {"postgres": 5432, "mlflow": 5000, "ray": 6379}  # inside the lab's own namespace: no clash
DATABASES = ("mlflow", "optuna")
#: seconds each service may take to answer (MLflow's server: 40-90 s on 2 cores)
START_TIMEOUT_S = {"postgres": 60, "mlflow": 240, "ray": 120}
LOOPBACK = ("127.0.0.1", "::1", "::ffff:127.0.0.1")


class LabError(LcewError):
    pass


class Lab:
    """The lab of one folder: its namespace is named after the folder, so two checkouts (or
    two CI clones) have two labs."""

    def __init__(self, root: str | os.PathLike | None = None) -> None:
        self.root = Path(root or os.environ.get("LCEW_LAB_DIR") or ".lab").resolve()
        tag = hashlib.sha1(str(self.root).encode()).hexdigest()[:8]
        self.netns = f"lcew-lab-{tag}"
        # Ray's unix sockets live under its temp dir: kept short (a socket path has 107 bytes)
        self.ray_tmp = Path("/tmp") / f"lcew-lab-{tag}"
        # PostgreSQL runs as its own account, which cannot enter a home or pytest's 0700 folders
        self.pg_data = Path("/var/tmp") / f"lcew-lab-{tag}" / "pg"

    @property
    def env_file(self) -> Path:
        return self.root / "lab.env"

    def env(self) -> dict[str, str]:
        """What a client in the lab needs: the tracking server, the Ray head, Optuna's storage."""
        return {
            "MLFLOW_TRACKING_URI": f"http://127.0.0.1:{PORTS['mlflow']}",
            "RAY_ADDRESS": f"127.0.0.1:{PORTS['ray']}",
            "RAY_AUTH_TOKEN_PATH": str(self.root / "ray_token"),
            "LCEW_OPTUNA_STORAGE": f"postgresql://lcew@127.0.0.1:{PORTS['postgres']}/optuna",
            "LCEW_LAB_NETNS": self.netns,
        }

    def running(self) -> bool:
        return subprocess.run(["ip", "netns", "pids", self.netns], capture_output=True).returncode == 0

    # -- commands -------------------------------------------------------------------------
    def up(self) -> dict[str, str]:
        if os.geteuid() != 0:
            raise LabError("the lab needs root: it runs its services in a network namespace of its own")
        if not (PG_BIN / "initdb").exists():
            raise LabError(f"PostgreSQL's programs are not in {PG_BIN} (apt-get install postgresql-15)")
        if self.running():
            raise LabError(f"the lab of {self.root} is already up (python -m lcew.lab down stops it)")
        self.root.mkdir(parents=True, exist_ok=True)
        started = time.monotonic()
        self._sh("ip", "netns", "add", self.netns)
        try:
            self._inside("ip", "link", "set", "lo", "up")
            timings = {"postgres": self._postgres(), "mlflow": self._mlflow(), "ray": self._ray()}
            self._only_loopback()
        except BaseException:
            self.down()
            raise
        self.env_file.write_text("".join(f"{k}={v}\n" for k, v in self.env().items()))
        timings["total"] = time.monotonic() - started
        (self.root / "timings.json").write_text(json.dumps(timings, indent=1))
        return self.env()

    def down(self) -> int:
        """Stop every process of the lab's namespace (PostgreSQL first, cleanly), remove the
        namespace; returns how many processes were stopped."""
        if not self.running():
            return 0
        if (self.pg_data / "postmaster.pid").exists():
            self._inside(
                *self._as_pg(PG_BIN / "pg_ctl", "-D", self.pg_data, "-m", "fast", "stop"), check=False
            )
        pids = self._pids()
        for sig, wait_s in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
            for pid in pids:
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait_s
            while self._pids() and time.monotonic() < deadline:
                time.sleep(0.2)
            if not self._pids():
                break
        self._sh("ip", "netns", "del", self.netns)
        self.env_file.unlink(missing_ok=True)
        shutil.rmtree(self.ray_tmp, ignore_errors=True)
        return len(pids)

    def exec(self, command: list[str]) -> None:
        """Replace this process by ``command`` inside the lab."""
        if not self.running():
            raise LabError(f"the lab of {self.root} is not up (python -m lcew.lab up)")
        env = {**os.environ, **self.env()}
        os.execvpe("ip", ["ip", "netns", "exec", self.netns, *command], env)

    # -- services -------------------------------------------------------------------------
    def _postgres(self) -> float:
        t = time.monotonic()
        data = self.pg_data
        if not (data / "PG_VERSION").exists():
            data.mkdir(parents=True, exist_ok=True)
            shutil.chown(data, PG_USER, PG_USER)
            data.chmod(0o700)
            self._sh(*self._as_pg(PG_BIN / "initdb", "-D", data, "-U", "lcew", "--auth=trust", "-E", "UTF8"))
        options = f"-c listen_addresses=127.0.0.1 -p {PORTS['postgres']} -k {data}"
        self._inside(
            *self._as_pg(
                PG_BIN / "pg_ctl", "-D", data, "-o", options, "-l", data / "server.log", "-w", "start"
            )
        )
        for db in DATABASES:
            self._inside(
                *self._as_pg(
                    PG_BIN / "createdb", "-h", "127.0.0.1", "-p", PORTS["postgres"], "-U", "lcew", db
                ),
                check=False,
            )
        return time.monotonic() - t

    def _mlflow(self) -> float:
        t = time.monotonic()
        artifacts = self.root / "artifacts"
        artifacts.mkdir(exist_ok=True)
        log = open(self.root / "mlflow.log", "ab")
        command = [
            "ip", "netns", "exec", self.netns, sys.executable, "-m", "mlflow", "server",
            "--backend-store-uri", f"postgresql://lcew@127.0.0.1:{PORTS['postgres']}/mlflow",
            "--artifacts-destination", artifacts,
            "--host", "127.0.0.1", "--port", PORTS["mlflow"], "--workers", "1",
        ]  # fmt: skip
        env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
        server = subprocess.Popen(
            [str(c) for c in command], stdout=log, stderr=log, start_new_session=True, env=env
        )
        url = f"http://127.0.0.1:{PORTS['mlflow']}/health"
        probe = f"import urllib.request; urllib.request.urlopen({url!r}, timeout=2).read()"
        self._wait("mlflow", [sys.executable, "-c", probe], self.root / "mlflow.log", server)
        return time.monotonic() - t

    def _ray(self) -> float:
        t = time.monotonic()
        token = self.root / "ray_token"
        if not token.exists():  # Ray 2.61 asks for token authentication by default
            token.write_text(secrets.token_hex(32))
            token.chmod(0o600)
        env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0"}
        self._inside(
            sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--port", PORTS["ray"],
            "--num-cpus", os.cpu_count() or 1, "--include-dashboard", "false",
            "--disable-usage-stats", "--temp-dir", self.ray_tmp,
            env=env,
        )  # fmt: skip
        return time.monotonic() - t

    def _only_loopback(self) -> None:
        listening = self._inside("ss", "-ltnH").stdout.split("\n")
        outside = [
            line for line in listening if line.split() and self._address(line.split()[3]) not in LOOPBACK
        ]
        if outside:
            raise LabError(f"a lab service listens beyond loopback: {outside[0].split()[3]}")

    @staticmethod
    def _address(local: str) -> str:
        return local.rsplit(":", 1)[0].strip("[]")

    # -- helpers --------------------------------------------------------------------------
    def _pids(self) -> list[int]:
        done = subprocess.run(["ip", "netns", "pids", self.netns], capture_output=True, text=True)
        return [int(p) for p in done.stdout.split()] if done.returncode == 0 else []

    def _as_pg(self, *args) -> list:
        return ["runuser", "-u", PG_USER, "--", *args]

    def _inside(self, *args, check: bool = True, env: dict | None = None) -> subprocess.CompletedProcess:
        return self._sh("ip", "netns", "exec", self.netns, *args, check=check, env=env)

    def _sh(self, *args, check: bool = True, env: dict | None = None) -> subprocess.CompletedProcess:
        done = subprocess.run([str(a) for a in args], capture_output=True, text=True, env=env, cwd="/")
        if check and done.returncode != 0:
            last = (done.stderr.strip() or done.stdout.strip() or "no output").splitlines()[-1]
            raise LabError(f"{Path(str(args[0])).name} {' '.join(map(str, args[1:3]))}: {last}")
        return done

    def _wait(self, service: str, probe: list, log: Path, process: subprocess.Popen) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S[service]
        while time.monotonic() < deadline:
            if self._inside(*probe, check=False).returncode == 0:
                return
            if process.poll() is not None:
                lines = log.read_text(errors="replace").strip().splitlines() or ["no output"]
                raise LabError(f"{service} exited with status {process.returncode}: {lines[-1]} (log: {log})")
            time.sleep(1.0)
        raise LabError(f"{service} did not answer within {START_TIMEOUT_S[service]} s (its log: {log})")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m lcew.lab", description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=("up", "down", "env", "exec"))
    parser.add_argument("args", nargs=argparse.REMAINDER, help="exec: the command to run in the lab")
    ns = parser.parse_args(argv)
    lab = Lab()
    try:
        if ns.command == "up":
            env = lab.up()
            timings = json.loads((lab.root / "timings.json").read_text())
            print(f"lab up in {timings['total']:.0f} s ({lab.netns}, loopback only):")
            print("".join(f"  {k}={v}\n" for k, v in env.items()), end="")
            print("run commands in it with: python -m lcew.lab exec -- CMD ...")
        elif ns.command == "down":
            print(f"lab down: {lab.down()} processes stopped")
        elif ns.command == "env":
            print("".join(f"{k}={v}\n" for k, v in lab.env().items()), end="")
        else:
            command = ns.args[1:] if ns.args[:1] == ["--"] else ns.args
            if not command:
                raise LabError("exec: no command given (python -m lcew.lab exec -- CMD ...)")
            lab.exec(command)
    except LabError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
