"""Safety and efficiency metrics of a simulation run (paper §4), on per-step vehicle states.

States are a long table ``time, vehicle, x, y, speed, accel, length, width`` at a fixed step
(x along the road, y lateral; centre positions). All functions are vectorised over steps.

* DRAC (Fu & Sayed 2021): ``(v_f - v_l)^2 / (2 gap)`` with a bumper-to-bumper gap, for a
  follower faster than its leader. The leader is the *nearest vehicle ahead that overlaps the
  follower laterally by at least* ``min_overlap_m`` (0.5 m) and is ahead by a positive
  bumper-to-bumper gap (SUMO's own leader counts side-by-side sublane cars 0.2 m apart, and
  a few centimetres of lateral overlap in a sublane graze gave a tail of 4-4000 m/s^2 that
  is no braking demand). A vehicle has DRAC in two roles: as follower (behind its leader)
  and as leader (the DRAC of the vehicle behind it: after a cut-in, the target-lane follower
  the LC vehicle put at risk).
  A laterally overlapping car whose box already overlaps the follower's (gap <= 0, which
  SUMO's sublane model allows without reporting a collision) is no leader: DRAC is undefined
  there. Such vehicle-steps are flagged ``box_overlap`` and counted, not hidden.
* jerk: the change of acceleration over a fixed window (default 1 s) divided by the window,
  so that it does not scale with 1 / step length.
* deceleration: the most negative acceleration.
* throughput: vehicles crossing ``x = x_end`` inside the measured interval.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lcew.risk.obb import drac
from lcew.simulation.compiled import step_leaders


def leader_drac(states: pd.DataFrame, min_overlap_m: float = 0.5, prt_s: float = 1.0) -> pd.DataFrame:
    """DRAC of every vehicle-step against its laterally overlapping leader (0 without one).

    Returns ``time, vehicle, leader, gap, drac, ttc, mdrac, box_overlap`` (steps in time order,
    a step's vehicles in their order in ``states``); ``ttc`` is the gap over the closing speed
    against the same leader (inf when not closing or without a leader); ``mdrac`` the DRAC of a
    driver who reacts only after ``prt_s`` (Kuang et al. 2015: closing speed / (2 (TTC - PRT)),
    inf when TTC <= PRT: no braking after the reaction avoids it). The compiled loop
    (:func:`lcew.simulation.compiled.step_leaders`); :func:`leader_drac_numpy` is its oracle.
    """
    t = states["time"].to_numpy(dtype=float)
    order = np.argsort(t, kind="stable")  # groupby("time") order: by time, then as listed
    t = t[order]
    starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1], True]) if len(t) else np.zeros(1, dtype=np.int64)
    col = lambda name: np.ascontiguousarray(states[name].to_numpy(dtype=float)[order])  # noqa: E731
    lead, gap, d, ttc, mdrac, boxed = step_leaders(
        starts.astype(np.int64),
        col("x"),
        col("y"),
        0.5 * col("length"),
        0.5 * col("width"),
        col("speed"),
        float(min_overlap_m),
        float(prt_s),
    )
    ids = states["vehicle"].to_numpy()[order]
    has = lead >= 0
    return pd.DataFrame(
        {
            "time": t,
            "vehicle": ids,
            "leader": np.where(has, ids[np.where(has, lead, 0)], None) if len(ids) else ids,
            "gap": gap,
            "drac": d,
            "ttc": ttc,
            "mdrac": mdrac,
            "box_overlap": boxed,
        }
    )


def leader_drac_numpy(states: pd.DataFrame, min_overlap_m: float = 0.5, prt_s: float = 1.0) -> pd.DataFrame:
    """The numpy oracle of :func:`leader_drac` (same arguments and result): each step's
    all-pairs matrices."""
    out = []
    for t, g in states.groupby("time", sort=True):
        x = g["x"].to_numpy()
        y = g["y"].to_numpy()
        half_l = 0.5 * g["length"].to_numpy()
        half_w = 0.5 * g["width"].to_numpy()
        v = g["speed"].to_numpy()
        ids = g["vehicle"].to_numpy()
        ahead = x[None, :] > x[:, None]  # j ahead of i
        overlap = (half_w[None, :] + half_w[:, None]) - np.abs(y[None, :] - y[:, None]) >= min_overlap_m
        gap = x[None, :] - x[:, None] - half_l[None, :] - half_l[:, None]
        beside = ahead & overlap
        boxed = (beside & (gap <= 0)).any(axis=1)
        cand = np.where(beside & (gap > 0), gap, np.inf)
        lead = np.argmin(cand, axis=1)
        has = np.isfinite(cand[np.arange(len(x)), lead])
        g_min = np.where(has, cand[np.arange(len(x)), lead], np.nan)
        d = np.where(has, drac(np.where(has, g_min, 1.0), v, np.where(has, v[lead], v)), 0.0)
        closing = np.where(has, v - v[lead], 0.0)
        ttc = np.where(closing > 0, np.where(has, g_min, 0.0) / np.where(closing > 0, closing, 1.0), np.inf)
        margin = ttc - prt_s
        mdrac = np.where(
            closing > 0,
            np.where(margin > 0, closing / (2.0 * np.where(margin > 0, margin, 1.0)), np.inf),
            0.0,
        )
        out.append(
            pd.DataFrame(
                {
                    "time": t,
                    "vehicle": ids,
                    "leader": np.where(has, ids[lead], None),
                    "gap": g_min,
                    "drac": d,
                    "ttc": ttc,
                    "mdrac": mdrac,
                    "box_overlap": boxed,
                }
            )
        )
    return pd.concat(out, ignore_index=True)


def windowed_jerk(states: pd.DataFrame, step_s: float, window_s: float = 1.0) -> pd.Series:
    """Per vehicle the largest |a(t) - a(t - window)| / window over its steps."""
    lag = max(1, round(window_s / step_s))
    s = states.sort_values(["vehicle", "time"])
    a = s["accel"].to_numpy()
    veh = s["vehicle"].to_numpy()
    same = np.zeros(len(a), dtype=bool)
    same[lag:] = veh[lag:] == veh[:-lag]
    jerk = np.full(len(a), np.nan)
    jerk[lag:] = np.abs(a[lag:] - a[:-lag]) / (lag * step_s)
    jerk[~same] = np.nan
    return pd.Series(jerk, index=s.index).groupby(veh).max().rename("max_jerk")


def per_vehicle_metrics(
    states: pd.DataFrame,
    vehicles: np.ndarray | None,
    step_s: float,
    jerk_window_s: float = 1.0,
    min_overlap_m: float = 0.5,
    leaders: pd.DataFrame | None = None,
    prt_s: float = 1.0,
) -> pd.DataFrame:
    """Per vehicle of ``vehicles`` (None: all): max DRAC, min TTC and max MDRAC as follower
    (``max_drac``, ``min_ttc``, ``max_mdrac``) and as leader (``max_drac_as_leader``,
    ``min_ttc_as_leader``, ``max_mdrac_as_leader``: of whoever follows it), max jerk, max
    deceleration, and its steps in box overlap with a car ahead (where DRAC is undefined).
    ``leaders``: :func:`leader_drac` of ``states`` if computed."""
    sub = states if vehicles is None else states[states["vehicle"].isin(vehicles)]
    d = leader_drac(states, min_overlap_m, prt_s) if leaders is None else leaders
    led = d[d["leader"].notna()].groupby("leader")
    as_leader, ttc_as_leader, mdrac_as_leader = led["drac"].max(), led["ttc"].min(), led["mdrac"].max()
    if vehicles is not None:
        d = d[d["vehicle"].isin(vehicles)]
    out = pd.DataFrame(
        {
            "max_drac": d.groupby("vehicle")["drac"].max(),
            "min_ttc": d.groupby("vehicle")["ttc"].min(),
            "max_mdrac": d.groupby("vehicle")["mdrac"].max(),
            "box_overlap_steps": d.groupby("vehicle")["box_overlap"].sum().astype(int),
            "max_jerk": windowed_jerk(sub, step_s, jerk_window_s),
            "max_decel": (-sub.groupby("vehicle")["accel"].min()).clip(lower=0.0),
        }
    )
    out["max_drac_as_leader"] = as_leader.reindex(out.index).fillna(0.0)
    out["min_ttc_as_leader"] = ttc_as_leader.reindex(out.index).fillna(np.inf)
    out["max_mdrac_as_leader"] = mdrac_as_leader.reindex(out.index).fillna(0.0)
    out.index.name = "vehicle"
    return out.reset_index()


def throughput(states: pd.DataFrame, x_end: float, t_start: float, t_end: float) -> int:
    """Vehicles whose centre crosses ``x_end`` with ``t_start <= time < t_end``."""
    s = states.sort_values(["vehicle", "time"])
    x = s["x"].to_numpy()
    veh = s["vehicle"].to_numpy()
    t = s["time"].to_numpy()
    cross = np.zeros(len(x), dtype=bool)
    cross[1:] = (veh[1:] == veh[:-1]) & (x[:-1] < x_end) & (x[1:] >= x_end)
    return int(np.unique(veh[cross & (t >= t_start) & (t < t_end)]).size)


#: a vehicle slower than this stands (SUMO's waiting time counts below 0.1 m/s)
STANDING_SPEED_MPS = 0.1


def longest_standstill(states: pd.DataFrame, step_s: float) -> float:
    """The longest time (s) any vehicle stood without interruption in ``states`` (rows of
    ``vehicle, time, speed``). A standing queue stands for tens of seconds at a time; SUMO's
    sublane deadlocks at a lane end (a merging car and the mainline car yielding to it wait for
    each other) stand until ``--time-to-teleport`` removes one of them."""
    if not len(states):
        return 0.0
    s = states.sort_values(["vehicle", "time"])
    veh = s["vehicle"].to_numpy()
    t = s["time"].to_numpy()
    standing = s["speed"].to_numpy() < STANDING_SPEED_MPS
    # a run of standing rows breaks at a new vehicle, a gap in its rows, or a moving row
    new_run = np.ones(len(s), dtype=bool)
    new_run[1:] = (veh[1:] != veh[:-1]) | (t[1:] - t[:-1] > 1.5 * step_s) | ~standing[:-1]
    run_id = np.cumsum(new_run)
    lengths = np.bincount(run_id[standing], minlength=run_id[-1] + 1)
    return float(lengths.max() * step_s)


# -- cross-check against SUMO's SSM device ---------------------------------------------------

#: SSM encounter type of a conflict in which the ego follows the foe (SUMO's
#: ENCOUNTER_TYPE_FOLLOWING_FOLLOWER); the device logs each conflict once per vehicle.
SSM_EGO_FOLLOWS = 2


def ssm_follower_drac(ssm_file, t_start: float = 0.0) -> pd.Series:
    """Per vehicle the largest DRAC SUMO's SSM device logged with that vehicle as follower,
    at ``time >= t_start``."""
    import xml.etree.ElementTree as ET

    best: dict[str, float] = {}
    for _, el in ET.iterparse(ssm_file, events=("end",)):
        if el.tag != "conflict":
            continue
        m = el.find("maxDRAC")
        if (
            m is not None
            and m.get("value") not in (None, "NA")
            and m.get("type") not in (None, "NA")
            and int(float(m.get("type"))) == SSM_EGO_FOLLOWS
            and float(m.get("time")) >= t_start
        ):
            ego, v = el.get("ego"), float(m.get("value"))
            best[ego] = max(best.get(ego, 0.0), v)
        el.clear()
    return pd.Series(best, name="ssm_max_drac", dtype=float)


def drac_cross_check(per_vehicle: pd.DataFrame, ssm: pd.Series, threshold: float) -> dict:
    """Agreement of our per-vehicle max DRAC with the SSM device's, over the vehicles of
    ``per_vehicle``. SSM logs a conflict only above its DRAC threshold, so vehicles are
    compared as flagged (above ``threshold``) or not, and by value where both flag them."""
    from scipy.stats import spearmanr

    ours = per_vehicle.set_index("vehicle")["max_drac"]
    theirs = ssm.reindex(ours.index).fillna(0.0)
    a, b = ours > threshold, theirs > threshold
    both = a & b
    out = {
        "vehicles": int(len(ours)),
        "threshold": float(threshold),
        "ours_above": int(a.sum()),
        "ssm_above": int(b.sum()),
        "both_above": int(both.sum()),
        "agreement": float((a == b).mean()) if len(ours) else float("nan"),
    }
    if both.sum() >= 3:
        rho = spearmanr(ours[both], theirs[both]).statistic
        out.update(
            {"spearman_both": float(rho), "median_ratio_both": float(np.median(ours[both] / theirs[both]))}
        )
    return out


def threshold_key(threshold: float) -> str:
    """2.4 -> "2_4", 3.0 -> "3" (metric and column names)."""
    return f"{threshold:g}".replace(".", "_")


def conflict_onsets(leaders: pd.DataFrame, ttc_level_s: float, t_start: float) -> pd.Series:
    """Per vehicle the first time (at or after ``t_start``) it is in a follower-leader pair of
    :func:`leader_drac` with TTC below ``ttc_level_s``, as follower or as leader."""
    c = leaders[(leaders["ttc"] < ttc_level_s) & (leaders["time"] >= t_start)]
    both = pd.concat(
        [
            c[["vehicle", "time"]],
            c.loc[c["leader"].notna(), ["leader", "time"]].rename(columns={"leader": "vehicle"}),
        ]
    )
    return both.groupby("vehicle")["time"].min()


def warning_episodes(warned: pd.DataFrame, step_s: float) -> pd.DataFrame:
    """``warned``: (time, vehicle) of the warned ego-steps -> one row per warning episode
    (consecutive warned steps of a vehicle): ``vehicle, start, end``."""
    if warned.empty:
        return pd.DataFrame(columns=["vehicle", "start", "end"])
    w = warned.sort_values(["vehicle", "time"], ignore_index=True)
    t, v = w["time"].to_numpy(), w["vehicle"].to_numpy()
    new = np.ones(len(w), dtype=bool)
    new[1:] = (v[1:] != v[:-1]) | (t[1:] - t[:-1] > 1.5 * step_s)
    episode = np.cumsum(new)
    return w.groupby(episode).agg(vehicle=("vehicle", "first"), start=("time", "min"), end=("time", "max"))


def warning_leads(episodes: pd.DataFrame, onsets: pd.Series, egos: set, window_s: float) -> pd.DataFrame:
    """Per conflict onset of an ego (``onsets``: vehicle -> time): whether a warning episode of
    that vehicle started within ``window_s`` before it (or at it), and the lead time from the
    earliest such start; NaN lead without one."""
    rows = []
    starts = episodes.groupby("vehicle")["start"].apply(np.sort) if len(episodes) else {}
    for vid, tc in onsets.items():
        if vid not in egos:
            continue
        s = starts[vid] if vid in starts else np.array([])
        before = s[(s <= tc) & (s >= tc - window_s)]
        rows.append(
            {"vehicle": vid, "onset": tc, "lead_s": float(tc - before.min()) if len(before) else np.nan}
        )
    return pd.DataFrame(rows, columns=["vehicle", "onset", "lead_s"])


def lane_change_pet(states: pd.DataFrame, crossings: pd.DataFrame) -> pd.Series:
    """Post-encroachment time of each lane change (``crossings`` rows of
    :func:`lcew.data.lane_changes.lane_crossings` on ``states`` sorted by vehicle and time):
    from the moment the LC vehicle is in the new lane until the front of the nearest vehicle
    behind it in that lane reaches the point where the LC vehicle's rear was — the time the
    follower had between the two occupying the same road. 0 when that front is already past
    it; inf when no follower reaches it in the states. Per vehicle the minimum over its lane
    changes."""
    if crossings.empty:
        return pd.Series(dtype=float, name="min_pet")
    veh, t, x = states["vehicle"].to_numpy(), states["time"].to_numpy(), states["x"].to_numpy()
    half = 0.5 * states["length"].to_numpy()
    lane = states["lane"].to_numpy()
    by_time = states.groupby("time").indices
    by_vehicle = states.groupby("vehicle").indices
    out = {}
    for r in crossings.itertuples():
        row = r.row
        tc, rear = t[row], x[row] - half[row]
        now = by_time[tc]
        behind = now[(lane[now] == r.to_lane) & (x[now] < x[row]) & (veh[now] != veh[row])]
        if not len(behind):
            continue
        f = behind[np.argmax(x[behind])]
        mine = by_vehicle[veh[f]]
        later = mine[t[mine] >= tc]
        front = x[later] + half[later]
        reached = np.flatnonzero(front >= rear)
        pet = float(t[later[reached[0]]] - tc) if len(reached) else np.inf
        out[veh[row]] = min(out.get(veh[row], np.inf), pet)
    return pd.Series(out, dtype=float, name="min_pet")
