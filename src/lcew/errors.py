"""Exceptions that users see: each names what is wrong and where."""

from __future__ import annotations

from typing import Any


def show(value: Any) -> str:
    """A value as a user reads it: numpy scalars as plain Python (``nan``, not
    ``np.float64(nan)``), strings quoted."""
    item = getattr(value, "item", None)
    if callable(item) and getattr(value, "shape", None) == ():
        value = item()
    return repr(value)


class LcewError(Exception):
    """Base class of every error lcew raises on purpose."""


class Interrupted(SystemExit):
    """A signal stopped the command (Ctrl-C: SIGINT, a scheduler or DVC: SIGTERM). Exit status
    128 + the signal's number, as a shell reports it; uncaught it ends the process without a
    traceback. ``where`` says how far it got ("at epoch 18 of 100")."""

    def __init__(self, signal_name: str, where: str = ""):
        import signal

        self.signal_name, self.where = signal_name, where
        super().__init__(128 + int(getattr(signal, signal_name)))

    def __reduce__(self):
        # a multirun's worker raises it and joblib pickles it back to the parent: rebuilt from
        # the signal's name (the default rebuilds from args, the exit code, and fails there)
        return (type(self), (self.signal_name, self.where))

    def __str__(self) -> str:
        return f"interrupted by {self.signal_name}" + (f" {self.where}" if self.where else "")


class CellFailed(Exception):
    """A grid cell's one-line error on its way back from a cluster worker to the launching
    process, which prints it and exits 2 (in a Ray worker a ``SystemExit`` kills the worker,
    and Ray retries the cell and reports a crash)."""

    def __init__(self, message: str):
        super().__init__(message)


class ConfigError(LcewError, ValueError):
    """A configuration value is invalid (raised before any expensive work starts)."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"config field '{field}': {message}")


class DataError(LcewError, ValueError):
    """Input data is invalid; the message names the file, row and field where known."""

    def __init__(
        self, message: str, *, file: str | None = None, row: int | None = None, field: str | None = None
    ):
        self.file, self.row, self.field = file, row, field
        where = ", ".join(
            p
            for p in (
                f"file '{file}'" if file is not None else "",
                f"row {row}" if row is not None else "",
                f"field '{field}'" if field is not None else "",
            )
            if p
        )
        super().__init__(f"{where}: {message}" if where else message)


class SimulationError(LcewError, RuntimeError):
    """SUMO failed or reported a state that invalidates the run."""


class MissingUpstreamError(LcewError, FileNotFoundError):
    """An input another stage writes does not exist yet."""

    def __init__(self, path, stage: str):
        self.path, self.stage = str(path), stage
        super().__init__(
            f"'{path}' does not exist: run `dvc repro {stage}` first (or `python -m lcew.{stage}`)"
        )


def require_upstream(path, stage: str):
    """``path`` (a Path) if it exists, else :class:`MissingUpstreamError` naming ``stage``."""
    from pathlib import Path

    path = Path(path)
    if not path.exists():
        raise MissingUpstreamError(path, stage)
    return path
