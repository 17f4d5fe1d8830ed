"""Closed-loop metrics on hand-made trajectories: DRAC, jerk, deceleration, throughput."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lcew.simulation.metrics import (
    leader_drac,
    longest_standstill,
    per_vehicle_metrics,
    throughput,
    windowed_jerk,
)


def _states(rows):
    return pd.DataFrame(rows, columns=["time", "vehicle", "x", "y", "speed", "accel"]).assign(
        length=4.0, width=2.0
    )


def test_drac_uses_the_nearest_laterally_overlapping_leader():
    s = _states(
        [
            (0.0, "f", 0.0, 0.0, 10.0, 0.0),
            (0.0, "side", 3.0, 2.5, 0.0, 0.0),  # ahead and close, but beside: not a leader
            (0.0, "l", 14.0, 0.5, 6.0, 0.0),  # overlaps laterally (0.5 < 2.0): the leader
            (0.0, "far", 30.0, 0.0, 0.0, 0.0),
        ]
    )
    d = leader_drac(s).set_index("vehicle")
    # gap 14 - 4 = 10 m bumper to bumper, closing 4 m/s: 16 / 20
    assert d.loc["f", "leader"] == "l" and d.loc["f", "drac"] == pytest.approx(0.8)
    assert d.loc["l", "leader"] == "far"  # 6 m/s behind a stopped car 12 m ahead
    assert d.loc["l", "drac"] == pytest.approx(36 / 24)
    assert d.loc["far", "drac"] == 0.0 and pd.isna(d.loc["far", "leader"])
    # TTC against the same leader: 10 m at 4 m/s closing; l: 12 m at 6 m/s; none ahead: inf
    assert d.loc["f", "ttc"] == pytest.approx(2.5) and d.loc["l", "ttc"] == pytest.approx(2.0)
    assert np.isinf(d.loc["far", "ttc"])
    m = per_vehicle_metrics(s, None, step_s=0.1).set_index("vehicle")
    assert m.loc["f", "min_ttc"] == pytest.approx(2.5) and m.loc["l", "min_ttc_as_leader"] == pytest.approx(
        2.5
    )
    assert np.isinf(m.loc["f", "min_ttc_as_leader"])  # nobody behind f


def test_the_compiled_leader_search_equals_the_numpy_oracle_on_ties_and_boxes():
    """Rounded positions (equal gaps: the first listed leader wins in both), cars side by side
    and overlapping boxes, steps with one vehicle or none with a leader, rows out of time order:
    the compiled loop gives the numpy oracle's every value, to the bit."""
    from lcew.simulation.metrics import leader_drac_numpy

    rng = np.random.default_rng(7)
    rows = []
    for k in range(120):
        n = int(rng.integers(1, 30))
        ids = rng.permutation(40)[:n]
        x = np.round(rng.uniform(0.0, 80.0, n))  # whole metres: tied positions and gaps
        y = rng.choice([0.0, 0.4, 1.7, 3.2, 3.6], n)  # same lane, grazing, beside
        v = rng.choice([0.0, 2.5, 3.0, 8.0], n)
        rows += [(round(0.1 * k, 1), f"v{i}", x[m], y[m], v[m], 0.0) for m, i in enumerate(ids)]
    s = _states(rows).assign(length=lambda f: rng.choice([4.0, 4.5, 12.0], len(f)))
    s = s.sample(frac=1.0, random_state=3)  # the table's rows in no particular order
    new, old = leader_drac(s, 0.5, 1.0), leader_drac_numpy(s, 0.5, 1.0)
    # the oracle's leader column is object where a step has no leader at all (pandas' concat)
    pd.testing.assert_frame_equal(
        new.astype({"leader": object}), old.astype({"leader": object}), check_exact=True
    )
    assert new["box_overlap"].any() and new["leader"].isna().any() and np.isinf(new["mdrac"]).any()
    assert (new["drac"] > 0).any() and len(new) == len(s)


def test_ttc_is_infinite_when_the_follower_is_not_closing_in():
    s = _states([(0.0, "f", 0.0, 0.0, 5.0, 0.0), (0.0, "l", 14.0, 0.0, 6.0, 0.0)])
    assert np.isinf(leader_drac(s).set_index("vehicle").loc["f", "ttc"])


def test_jerk_over_a_window_does_not_scale_with_the_step():
    for step in (0.05, 0.1, 0.2):
        t = np.arange(0, 4, step)
        a = np.where(t < 2, 0.0, 2.0)  # a 2 m/s^2 step at t = 2 s
        s = _states([(ti, "v", 0.0, 0.0, 10.0, ai) for ti, ai in zip(t, a)])
        assert windowed_jerk(s, step, 1.0)["v"] == pytest.approx(2.0)


def test_per_vehicle_metrics_and_throughput():
    rows = []
    for k in range(30):
        t = 0.1 * k
        rows.append((t, "a", 430.0 + 1.0 * k, 0.0, 10.0, -3.0 if k == 10 else 0.0))
        rows.append((t, "b", 400.0 + 0.1 * k, 5.0, 1.0, 0.0))
    s = _states(rows)
    m = per_vehicle_metrics(s, np.array(["a"]), step_s=0.1).set_index("vehicle")
    assert m.loc["a", "max_decel"] == pytest.approx(3.0)
    assert m.loc["a", "max_jerk"] == pytest.approx(3.0)
    assert throughput(s, 440.0, 0.0, 3.0) == 1  # "a" crosses at t = 1.0 s
    assert throughput(s, 440.0, 1.5, 3.0) == 0  # ... not inside this interval


def test_a_car_whose_box_already_overlaps_is_no_leader():
    s = _states(
        [
            (0.0, "f", 0.0, 0.0, 10.0, 0.0),
            (0.0, "overlap", 3.0, 1.0, 2.0, 0.0),  # 3 m ahead, 4 m long: boxes overlap (gap -1 m)
            (0.0, "l", 20.0, 0.0, 5.0, 0.0),
        ]
    )
    d = leader_drac(s).set_index("vehicle")
    assert d.loc["f", "leader"] == "l" and d.loc["f", "drac"] == pytest.approx(25 / 32)
    assert bool(d.loc["f", "box_overlap"]) and not bool(d.loc["l", "box_overlap"])


def test_ssm_output_is_read_as_the_follower_max_drac(tmp_path):
    from lcew.simulation.metrics import drac_cross_check, ssm_follower_drac

    (tmp_path / "ssm.xml").write_text("""<SSMLog>
  <conflict begin="1.0" end="3.0" ego="a" foe="b">
    <maxDRAC time="2.0" position="0,0" type="2" value="1.50"/>
  </conflict>
  <conflict begin="1.0" end="3.0" ego="b" foe="a">
    <maxDRAC time="2.0" position="0,0" type="3" value="1.50"/>
  </conflict>
  <conflict begin="5.0" end="9.0" ego="a" foe="c">
    <maxDRAC time="6.0" position="0,0" type="2" value="2.25"/>
  </conflict>
  <conflict begin="0.0" end="0.5" ego="c" foe="d">
    <maxDRAC time="0.2" position="0,0" type="2" value="4.00"/>
  </conflict>
  <conflict begin="5.0" end="9.0" ego="d" foe="a">
    <maxDRAC time="NA" position="NA" type="NA" value="NA"/>
  </conflict>
</SSMLog>""")
    ssm = ssm_follower_drac(tmp_path / "ssm.xml", t_start=1.0)
    assert ssm.to_dict() == {"a": 2.25}  # b only leads; c's conflict is before t_start
    ours = pd.DataFrame({"vehicle": ["a", "b", "c", "e"], "max_drac": [2.0, 0.1, 0.8, 0.0]})
    c = drac_cross_check(ours, ssm, threshold=0.5)
    assert (c["ours_above"], c["ssm_above"], c["both_above"]) == (2, 1, 1)
    assert c["agreement"] == 0.75 and "spearman_both" not in c


def test_warning_episodes_and_their_lead_before_a_conflict():
    from lcew.simulation.metrics import conflict_onsets, warning_episodes, warning_leads

    step = 0.1
    times = [1.0, 1.1, 1.2, 2.0, 2.1, 5.0]  # a: three episodes (1.0-1.2, 2.0-2.1, 5.0)
    warned = pd.DataFrame({"time": times + [3.0], "vehicle": ["a"] * 6 + ["b"]})
    ep = warning_episodes(warned, step)
    assert ep.groupby("vehicle").size().to_dict() == {"a": 3, "b": 1}
    assert ep[ep["vehicle"] == "a"]["start"].tolist() == [1.0, 2.0, 5.0]
    onsets = pd.Series({"a": 3.5, "b": 10.0, "c": 4.0})  # c was never an ego
    leads = warning_leads(ep, onsets, egos={"a", "b"}, window_s=3.0).set_index("vehicle")
    assert leads.loc["a", "lead_s"] == pytest.approx(2.5)  # from the earliest start within 3 s (1.0)
    assert np.isnan(leads.loc["b", "lead_s"]) and "c" not in leads.index  # b's warning: 7 s before
    # onsets from the leader table: the first time a vehicle is in a pair below the level
    s = _states(
        [(t, "f", 10.0 * t, 0.0, 10.0, 0.0) for t in (0.0, 1.0, 2.0)]
        + [(t, "l", 30.0 + 2.0 * t, 0.0, 2.0, 0.0) for t in (0.0, 1.0, 2.0)]
    )
    from lcew.simulation.metrics import leader_drac

    d = leader_drac(s)  # gaps 26, 18, 10 m at 8 m/s closing: TTC 3.25, 2.25, 1.25 s
    on = conflict_onsets(d, 1.5, t_start=0.0)
    assert on.to_dict() == {"f": 2.0, "l": 2.0}
    assert conflict_onsets(d, 1.5, t_start=2.5).empty


def test_mdrac_waits_out_the_reaction_time():
    s = _states(
        [
            (0.0, "f", 0.0, 0.0, 10.0, 0.0),
            (0.0, "l", 14.0, 0.5, 6.0, 0.0),  # 10 m ahead, closing 4 m/s: TTC 2.5 s
            (0.0, "far", 30.0, 0.0, 0.0, 0.0),  # 12 m ahead of l at 6 m/s: TTC 2.0 s
            (0.0, "g", 60.0, 0.0, 20.0, 0.0),
            (0.0, "h", 72.0, 0.0, 5.0, 0.0),  # 8 m ahead of g, closing 15 m/s: TTC 0.53 s
        ]
    )
    d = leader_drac(s, prt_s=1.0).set_index("vehicle")
    assert d.loc["f", "mdrac"] == pytest.approx(4 / (2 * 1.5))
    assert d.loc["l", "mdrac"] == pytest.approx(6 / (2 * 1.0))
    assert np.isinf(d.loc["g", "mdrac"])  # TTC below the reaction time: no braking after it avoids it
    assert d.loc["far", "mdrac"] == 0.0
    m = per_vehicle_metrics(s, None, step_s=0.1, prt_s=1.0).set_index("vehicle")
    assert np.isinf(m.loc["h", "max_mdrac_as_leader"]) and m.loc["f", "max_mdrac"] == pytest.approx(4 / 3)


def test_the_pet_of_a_lane_change_is_the_time_its_follower_takes_to_its_rear():
    from lcew.data.lane_changes import lane_crossings
    from lcew.simulation.metrics import lane_change_pet

    rows = []
    for k in range(40):
        t = round(0.1 * k, 1)
        # c drives at 5 m/s and moves from lane 0 to lane 1 at t = 1.0 (x = 25, rear at 23)
        rows.append((t, "c", 20.0 + 5.0 * t, 0.0, 5.0, 0.0, 0 if t < 1.0 else 1))
        # f in lane 1 at 10 m/s, at x = 5 when c enters: its front (x + 2) reaches 23 at t = 2.6
        rows.append((t, "f", -5.0 + 10.0 * t, 3.5, 10.0, 0.0, 1))
    s = pd.DataFrame(rows, columns=["time", "vehicle", "x", "y", "speed", "accel", "lane"]).assign(
        length=4.0, width=2.0
    )
    s = s.sort_values(["vehicle", "time"], ignore_index=True)
    key = pd.factorize(s["vehicle"])[0]
    cross = lane_crossings(key, s["lane"].to_numpy(), 5)
    pet = lane_change_pet(s, cross)
    assert pet.to_dict() == {"c": pytest.approx(1.6)}
    # a follower already past the LC vehicle's rear: PET 0
    late = s.assign(x=np.where(s["vehicle"] == "f", s["x"] + 16.5, s["x"]))
    assert lane_change_pet(late, cross)["c"] == 0.0


def test_longest_standstill_counts_uninterrupted_standing_of_one_vehicle():
    step = 0.1
    t = np.round(np.arange(0, 60, step), 1)
    a = np.where((t >= 10) & (t < 40), 0.0, 3.0)  # "a" stands 30 s ...
    a[(t >= 20) & (t < 20.5)] = 0.5  # ... broken by a creep: runs of 10 s and 19.5 s
    b = np.where(t < 25, 0.05, 2.0)  # "b" stands 25 s but leaves the segment after 12 s ...
    rows = pd.DataFrame({"vehicle": "a", "time": t, "speed": a})
    seen = np.concatenate([t[t < 12], t[t >= 30]])  # ... and returns moving
    rows = pd.concat([rows, pd.DataFrame({"vehicle": "b", "time": seen, "speed": b[np.isin(t, seen)]})])
    assert longest_standstill(rows.sample(frac=1.0, random_state=0), step) == pytest.approx(19.5)
    # a gap in a vehicle's rows ends its run; the same vehicle standing without the creep: 30 s
    a[(t >= 20) & (t < 20.5)] = 0.0
    rows.loc[rows["vehicle"] == "a", "speed"] = a
    assert longest_standstill(rows, step) == pytest.approx(30.0)
    assert longest_standstill(rows.iloc[:0], step) == 0.0
