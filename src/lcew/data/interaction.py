"""Readers of INTERACTION-dataset trackfiles, with validation that names file, row and field.

Two file kinds (CSV — plain or gzip-compressed, `.csv.gz` or a gzip file named `.csv` — or
Parquet with the same columns):

* recorded trackfiles ``vehicle_tracks_NNN.csv``: ``track_id, frame_id, timestamp_ms,
  agent_type, x, y, vx, vy, psi_rad, length, width``; each file is one scene (its own
  recording, so track ids of different files are different vehicles);
* competition files: the same columns after a leading ``case_id``; each case is one scene.

The reader returns one tidy table with a ``scene`` column (``"<file stem>"`` or
``"<file stem>#<case_id>"``) so that (scene, track_id) identifies a vehicle everywhere.
Rows are numbered as in the file: ``row`` in an error is the 1-based data row (header excluded).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from lcew.errors import DataError, show
from lcew.frames import FRAME_MS

log = logging.getLogger(__name__)

TRACK_COLUMNS = [
    "track_id",
    "frame_id",
    "timestamp_ms",
    "agent_type",
    "x",
    "y",
    "vx",
    "vy",
    "psi_rad",
    "length",
    "width",
]
NUMERIC_COLUMNS = ["x", "y", "vx", "vy", "psi_rad", "length", "width"]
TRACK_SUFFIXES = (".csv", ".csv.gz", ".parquet")
GZIP_MAGIC = b"\x1f\x8b"


def is_trackfile(path: Path) -> bool:
    return path.name.endswith(TRACK_SUFFIXES) and not path.name.startswith(".")


def scene_name(path: Path) -> str:
    """The file's name without its trackfile suffix (``vehicle_tracks_000.csv.gz`` ->
    ``vehicle_tracks_000``): the scene of a recorded file, the prefix of a case's."""
    name = path.name
    for suffix in sorted(TRACK_SUFFIXES, key=len, reverse=True):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def find_trackfiles(directory: str | os.PathLike) -> list[Path]:
    """Trackfiles of a folder (recorded or competition), sorted by name."""
    directory = Path(directory)
    if directory.is_file():
        raise DataError(
            "is a file, not a folder: data.path names the folder of the trackfiles "
            "and the map (data.tracks_glob picks files in it)",
            file=str(directory),
            field="data.path",
        )
    if not directory.is_dir():
        raise DataError("data folder does not exist", file=str(directory), field="data.path")
    files = sorted(p for p in directory.iterdir() if is_trackfile(p))
    if not files:
        raise DataError(f"no trackfiles ({', '.join(TRACK_SUFFIXES)}) in the folder", file=str(directory))
    return files


INTEGER_COLUMNS = ["track_id", "frame_id", "timestamp_ms"]
#: typical frame spacing of a 10 Hz track in other time units -> the unit's name
_OTHER_TIME_UNITS = {0.1: "seconds", 1e5: "microseconds", 1e8: "nanoseconds"}


def _load(path: Path) -> pd.DataFrame:
    try:
        if path.suffix == ".parquet":
            raw = pd.read_parquet(path)
        else:
            with open(path, "rb") as fh:
                gzipped = fh.read(2) == GZIP_MAGIC
            if gzipped and not path.name.endswith(".gz"):
                log.warning("%s is gzip-compressed though named .csv: read as gzip", path)
            raw = pd.read_csv(path, compression="gzip" if gzipped else None)
    except pd.errors.EmptyDataError:
        raise DataError("the file is empty (no header, no rows)", file=str(path)) from None
    except Exception as exc:  # pandas raises many kinds
        raise DataError(f"cannot read trackfile: {exc}", file=str(path)) from exc
    if len(raw.columns) == 1:
        header = str(raw.columns[0])
        for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
            if sep in header:
                raise DataError(
                    f"the columns are separated by {name}, not commas (header "
                    f"{header[:60]!r}); INTERACTION trackfiles are comma-separated",
                    file=str(path),
                    row=0,
                )
    return raw


def read_trackfile(path: str | os.PathLike, *, agent_types: Iterable[str] = ("car",)) -> pd.DataFrame:
    """Read and validate one trackfile; returns the tidy table (scene, track_id, frame_id, ...)."""
    path = Path(path)
    raw = _load(path)
    competition = "case_id" in raw.columns
    missing = [c for c in TRACK_COLUMNS if c not in raw.columns]
    if missing:
        raise DataError(
            f"missing column(s) {', '.join(missing)}; expected "
            f"{'case_id, ' if competition else ''}{', '.join(TRACK_COLUMNS)}",
            file=str(path),
            field=missing[0],
        )
    if raw.empty:
        raise DataError("the file has a header but no data rows", file=str(path))
    raw = raw.reset_index(drop=True)
    raw["_row"] = np.arange(1, len(raw) + 1)
    _check_repeated_header(raw, path)
    df = raw[raw["agent_type"].isin(list(agent_types))]
    if df.empty:
        found = raw["agent_type"].astype(str).value_counts()
        listing = ", ".join(f"{t!r} ({n} rows)" for t, n in found.head(6).items())
        raise NoAgentRows(
            f"no rows of agent types {list(agent_types)}; the file has {listing} "
            "(agent types are case-sensitive; set data.agent_types)",
            file=str(path),
            field="agent_type",
        )
    integers = INTEGER_COLUMNS + (["case_id"] if competition else [])
    _check_numeric(df, path, integers + NUMERIC_COLUMNS)
    # text columns (a stray string in a row of another agent type) become numbers once checked
    df = df.assign(**{c: pd.to_numeric(df[c]) for c in integers + NUMERIC_COLUMNS})
    _check_time_unit(df, path)
    _check_integers(df, path, integers)
    if (df["length"] <= 0).any() or (df["width"] <= 0).any():
        bad = df[(df["length"] <= 0) | (df["width"] <= 0)].iloc[0]
        field = "length" if bad["length"] <= 0 else "width"
        raise DataError(
            f"vehicle size must be > 0, got {bad[field]}", file=str(path), row=int(bad["_row"]), field=field
        )
    if competition:
        scene = scene_name(path) + "#" + df["case_id"].astype(np.int64).astype(str)
    else:
        scene = pd.Series(scene_name(path), index=df.index)
    out = df.assign(
        scene=scene.to_numpy(),
        track_id=df["track_id"].astype(np.int64),
        frame_id=df["frame_id"].astype(np.int64),
        timestamp_ms=df["timestamp_ms"].astype(np.int64),
    )
    out = out[["scene", *TRACK_COLUMNS, "_row"]].sort_values(
        ["scene", "track_id", "frame_id"], kind="stable", ignore_index=True
    )
    _check_keys_and_rate(out, path)
    return out.drop(columns="_row")


class NoAgentRows(DataError):
    """A trackfile without rows of the agent types asked for."""


def _check_repeated_header(raw: pd.DataFrame, path: Path) -> None:
    """A data row that spells the column names: two files joined (``cat a.csv b.csv``)."""
    same = np.ones(len(raw), dtype=bool)
    for col in ("track_id", "frame_id", "x"):
        same &= raw[col].astype(str).str.strip().to_numpy() == col
    if same.any():
        row = int(raw["_row"].to_numpy()[np.flatnonzero(same)[0]])
        raise DataError(
            "the row repeats the header: two trackfiles joined into one (e.g. `cat a.csv b.csv`)? "
            "Keep one file per recording, each with one header",
            file=str(path),
            row=row,
        )


def _check_numeric(df: pd.DataFrame, path: Path, columns: list[str]) -> None:
    for col in columns:
        values = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(
                f"value {show(df[col].iloc[i])} is not a finite number",
                file=str(path),
                row=int(df["_row"].iloc[i]),
                field=col,
            )


def _check_integers(df: pd.DataFrame, path: Path, columns: list[str]) -> None:
    """Ids and frame numbers must be whole numbers: 50.5 is refused, not truncated to 50."""
    for col in columns:
        values = pd.to_numeric(df[col]).to_numpy(dtype=float)
        bad = values != np.round(values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(
                f"value {show(values[i])} is not an integer",
                file=str(path),
                row=int(df["_row"].iloc[i]),
                field=col,
            )


def _check_time_unit(df: pd.DataFrame, path: Path) -> None:
    """``timestamp_ms`` in another unit (seconds: 0.1 apart at 10 Hz) is named as such."""
    keys = [c for c in ("case_id", "track_id") if c in df.columns]
    order = df.sort_values([*keys, "frame_id"], kind="stable")
    ts = pd.to_numeric(order["timestamp_ms"]).to_numpy(dtype=float)
    same = np.ones(len(order) - 1, dtype=bool) if len(order) > 1 else np.zeros(0, dtype=bool)
    for c in keys:
        v = order[c].to_numpy()
        same &= v[1:] == v[:-1]
    step = pd.to_numeric(order["frame_id"]).to_numpy(dtype=float)
    one_frame = same & (np.diff(step) == 1)
    if not one_frame.any():
        return
    spacing = float(np.median(np.diff(ts)[one_frame]))
    for typical, unit in _OTHER_TIME_UNITS.items():
        if abs(spacing - typical) <= 0.02 * typical:
            raise DataError(
                f"timestamps look like {unit} (consecutive frames {spacing:g} apart); "
                f"the field is in milliseconds ({FRAME_MS} apart at 10 Hz)",
                file=str(path),
                field="timestamp_ms",
            )


def _check_keys_and_rate(df: pd.DataFrame, path: Path) -> None:
    """Unique (track, frame); consecutive frames of a track 1 frame and 100 ms apart."""

    def fail_at(bad: np.ndarray, message, field: str) -> None:
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(message(i), file=str(path), row=int(df["_row"].iloc[i]), field=field)

    tid, frame, ts = (df[c].to_numpy() for c in ("track_id", "frame_id", "timestamp_ms"))
    fail_at(
        df.duplicated(["scene", "track_id", "frame_id"], keep="first").to_numpy(),
        lambda i: f"duplicate (track_id, frame_id) = ({tid[i]}, {frame[i]})",
        "frame_id",
    )
    # row i > 0 continues the track of row i - 1
    cont = np.concatenate(
        [[False], (df["scene"].to_numpy()[1:] == df["scene"].to_numpy()[:-1]) & (tid[1:] == tid[:-1])]
    )
    dframe = np.diff(frame, prepend=frame[:1])
    fail_at(
        cont & (dframe != 1),
        lambda i: f"frame gap in track {tid[i]}: frame {frame[i - 1]} is followed by {frame[i]}",
        "frame_id",
    )
    dt = np.diff(ts, prepend=ts[:1])
    fail_at(
        cont & (np.abs(dt - FRAME_MS) > 1),
        lambda i: f"frame rate is not 10 Hz: consecutive frames {dt[i]} ms apart (expected {FRAME_MS} ms)",
        "timestamp_ms",
    )


def read_tracks(paths: Iterable[str | os.PathLike], *, agent_types: Iterable[str] = ("car",)) -> pd.DataFrame:
    """Read several trackfiles into one table; each file (or case) stays its own scene."""
    frames, without = [], []
    for p in paths:
        try:
            frames.append(read_trackfile(p, agent_types=agent_types))
        except NoAgentRows as exc:  # another agent kind's file beside the vehicles' ones
            without.append(exc)
    if not frames and without:
        raise (
            without[0]
            if len(without) == 1
            else DataError(
                f"none of the {len(without)} trackfiles has rows of agent types {list(agent_types)} "
                f"(first: {without[0]})"
            )
        )
    if not frames:
        raise DataError("no trackfiles given")
    for exc in without:
        log.warning("skipped: %s", exc)
    return pd.concat(frames, ignore_index=True)
