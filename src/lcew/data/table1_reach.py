"""Table 1 at other ROI reaches: how much of its direct / forward / rear split is the ROI's
geometry rather than the traffic.

The paper's ROI reaches 5 s of time headway ahead and 250 m behind (§3.2), yet the ROIs it
draws hold 7 and 9 vehicles (Fig. 8a, 9a): a drone's view bounds the rear area of a real
recording long before 250 m. A recording with a longer upstream queue fills the rear area,
and its pairs among rear vehicles then dominate Table 1. This table repeats Table 1 over a
grid of forward headways x rear ranges (the configured ROI among them, so one row is Table 1
itself), with the ROI's size at each, so that a split can be compared at a like ROI size.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import pandas as pd

from lcew.data.roi import RISK_CLASSES, RoiConfig, risk_pairs, risk_table, roi_counts, roi_membership
from lcew.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class Table1ReachConfig:
    #: forward areas (s of time headway) and rear ranges (m); the configured ROI's are added
    front_thw_s: tuple[float, ...]
    rear_range_m: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("front_thw_s", "rear_range_m"):
            bad = [v for v in getattr(self, name) if not isinstance(v, (int, float)) or not v > 0]
            if bad:
                raise ConfigError(f"table1_reach.{name}", f"every value must be a number > 0, got {bad[0]!r}")


COLUMNS = [
    "front_thw_s",
    "rear_range_m",
    "configured",
    "roi_size_mean",
    "roi_size_median",
    "roi_front_mean",
    "roi_rear_mean",
    "hazardous",
    *(f"{c}_{k}" for c in RISK_CLASSES for k in ("frequency", "proportion")),
]


def table1_by_reach(
    road_tracks: pd.DataFrame,
    events: pd.DataFrame,
    roi_cfg: RoiConfig,
    grid: Table1ReachConfig,
    roi: pd.DataFrame | None = None,
    pairs: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """One row per (forward headway, rear range): the ROI's size and Table 1 there.

    The ROI is built once per forward headway at the longest rear range; a shorter range keeps
    the members with ``ds >= -range`` (the rear rule is that bound alone, :func:`lcew.data.roi.in_roi`).
    ``roi`` and ``pairs``: the configured ROI's members and pairs where the caller has them
    (the extraction built them for Table 1), used instead of building them again.
    """
    fronts = sorted({float(v) for v in grid.front_thw_s} | {float(roi_cfg.front_thw_s)})
    rears = sorted({float(v) for v in grid.rear_range_m} | {float(roi_cfg.rear_range_m)}, reverse=True)
    rows = []
    for front in fronts:
        widest = replace(roi_cfg, front_thw_s=front, rear_range_m=rears[0])
        known = roi is not None and widest == roi_cfg
        roi_all = roi if known else roi_membership(road_tracks, events, widest)
        for rear in rears:
            members = roi_all[roi_all["is_ego"].to_numpy() | (roi_all["ds"].to_numpy() >= -rear)]
            cfg = replace(widest, rear_range_m=rear)
            reuse = pairs is not None and cfg == roi_cfg
            table = risk_table(pairs if reuse else risk_pairs(road_tracks, members, events, cfg), cfg)
            by_frame = roi_counts(members)
            row = {
                "front_thw_s": front,
                "rear_range_m": rear,
                "configured": front == roi_cfg.front_thw_s and rear == roi_cfg.rear_range_m,
                # per LC frame (the ego is in every frame's ROI, and counted in its size)
                "roi_size_mean": float(by_frame["size"].mean()),
                "roi_size_median": float(by_frame["size"].median()),
                "roi_front_mean": float(by_frame["front"].mean()),
                "roi_rear_mean": float(by_frame["rear"].mean()),
                "hazardous": int(table["frequency"].sum()),
            }
            for r in table.itertuples():
                row[f"{r.risk_type}_frequency"] = int(r.frequency)
                row[f"{r.risk_type}_proportion"] = float(r.proportion)
            rows.append(row)
    return pd.DataFrame(rows, columns=COLUMNS)
