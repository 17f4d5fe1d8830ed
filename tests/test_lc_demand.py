"""The demand's lane-change side: each driver's gap acceptance, and the paper's penetration as
demand (LC demand rising with p, equipped LC vehicles p of all vehicles, the other mainline
drivers keeping their lane)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lcew.errors import ConfigError
from lcew.pipeline.defaults import default
from lcew.risk.warnings import WarningDecision
from lcew.simulation.closed_loop import ClosedLoopConfig, equipment_draw, run_closed_loop
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.scenario import ROLE_CHANGE, ROLE_FREE, ROLE_KEEP, ROLE_MERGE, demand_schedule

HOUR = 3600.0


def _with(scenario: ScenarioConfig, *, demand: dict | None = None, drivers: dict | None = None):
    return dataclasses.replace(
        scenario,
        demand=dataclasses.replace(scenario.demand, **(demand or {})),
        drivers=dataclasses.replace(scenario.drivers, **(drivers or {})),
    )


def test_an_lc_share_keeps_both_flows_and_adds_mainline_lc_vehicles():
    """The default composition (lc_ramp_fraction null): the ramp at its demand in every row,
    mainline drivers asked to change making p of all vehicles, the total unchanged."""
    base = default(ScenarioConfig)
    assert base.demand.lc_ramp_fraction is None
    total = base.demand.mainline_veh_h + base.demand.ramp_veh_h
    free = demand_schedule(base, 2 * HOUR, seed=4)
    assert set(free["role"]) == {ROLE_FREE} and free["lc_at_m"].isna().all()
    free_ramp = free["vehicle"].str.startswith("ramp.").sum()
    for share in (0.05, 0.25):
        sched = demand_schedule(_with(base, demand={"lc_share": share}), 2 * HOUR, seed=4)
        assert len(sched) / 2 == pytest.approx(total, rel=0.05)  # the same veh/h in all
        ramp = sched["vehicle"].str.startswith("ramp.")
        assert ramp.sum() == free_ramp  # the ramp's arrivals are the free demand's
        assert (sched.loc[ramp, "role"] == ROLE_MERGE).all()
        assert set(sched.loc[~ramp, "role"]) == {ROLE_CHANGE, ROLE_KEEP}
        roles = sched["role"].value_counts(normalize=True)
        assert roles[ROLE_CHANGE] == pytest.approx(share, abs=0.015)  # p of all vehicles
        lc_share = _with(base, demand={"lc_share": share}).demand.lc_share_of_all()
        assert roles[ROLE_MERGE] + roles[ROLE_CHANGE] == pytest.approx(lc_share, abs=0.02)
        at = sched.loc[sched["role"] == ROLE_CHANGE, "lc_at_m"]
        lo, hi = base.demand.lc_window_m
        assert at.between(lo, hi).all() and at.std() > (hi - lo) / 5  # spread over the window
        assert sched.loc[sched["role"] != ROLE_CHANGE, "lc_at_m"].isna().all()


def test_an_lc_share_with_a_ramp_fraction_splits_the_same_total_into_roles():
    """The earlier composition (lc_ramp_fraction a number): of the same total a share p are
    LC vehicles, that fraction of them ramp merges."""
    base = _with(default(ScenarioConfig), demand={"lc_ramp_fraction": 0.8})
    total = base.demand.mainline_veh_h + base.demand.ramp_veh_h
    for share in (0.05, 0.25):
        sched = demand_schedule(_with(base, demand={"lc_share": share}), 2 * HOUR, seed=4)
        assert len(sched) / 2 == pytest.approx(total, rel=0.05)
        roles = sched["role"].value_counts(normalize=True)
        assert roles[ROLE_MERGE] + roles[ROLE_CHANGE] == pytest.approx(share, abs=0.015)
        assert roles[ROLE_MERGE] / (roles[ROLE_MERGE] + roles[ROLE_CHANGE]) == pytest.approx(0.8, abs=0.08)
        assert _with(base, demand={"lc_share": share}).demand.lc_share_of_all() == pytest.approx(share)


@pytest.mark.parametrize("ramp_fraction", [None, 0.8])
def test_equipped_lc_vehicles_are_the_penetration_of_all_vehicles(ramp_fraction):
    """The paper's penetration (equipped LC vehicles / all vehicles = p) from the equipment
    draws of a 2-h schedule: only LC vehicles by design, ramp merges and mainline changers at
    the same rate; under a ramp fraction every LC vehicle (their share is p itself). At 90 %,
    beyond the mainline's share, every mainline vehicle is an LC vehicle."""
    for p in (0.05, 0.25, 0.9):
        scenario = _with(default(ScenarioConfig), demand={"lc_share": p, "lc_ramp_fraction": ramp_fraction})
        sched = demand_schedule(scenario, 2 * HOUR, seed=6)
        by_design = sched["role"].isin([ROLE_MERGE, ROLE_CHANGE]).to_numpy()
        share = scenario.demand.lc_share_of_all()
        draws = np.array(
            [equipment_draw(6, v, bool(lc), share) for v, lc in zip(sched["vehicle"], by_design)]
        )
        equipped = draws < p
        assert equipped.mean() == pytest.approx(p, abs=0.02)  # 3 SD of 4200 draws
        assert not equipped[~by_design].any()
        if ramp_fraction is not None:
            assert equipped[by_design].all()
            continue
        assert 0 < equipped[by_design].mean() < 1
        for role in (ROLE_MERGE, ROLE_CHANGE):  # both kinds of LC vehicle are egos, alike
            of_role = (sched["role"] == role).to_numpy()
            assert equipped[of_role].mean() == pytest.approx(p / share, abs=0.06)
        if p == 0.25:  # a ramp merge equipped at 5 % is at 25 % too: its draw is the same
            merge = (sched["role"] == ROLE_MERGE).to_numpy()
            low_share = _with(scenario, demand={"lc_share": 0.05}).demand.lc_share_of_all()
            at_5 = np.array([equipment_draw(6, v, True, low_share) < 0.05 for v in sched["vehicle"][merge]])
            assert at_5.any() and not (at_5 & ~equipped[merge]).any()


def test_gap_acceptance_is_drawn_per_driver_without_moving_the_arrivals():
    base = default(ScenarioConfig)
    spread = demand_schedule(_with(base, drivers={"lc_assertive_log_sd": 0.3}), HOUR, seed=9)
    one = demand_schedule(_with(base, drivers={"lc_assertive_log_sd": 0.0}), HOUR, seed=9)
    cols = ["vehicle", "depart_s", "lane", "speed_factor"]
    assert spread[cols].equals(one[cols])  # the arrivals and speed factors of the seed stay
    assert (one["lc_assertive"] == base.drivers.lc_assertive_median).all()
    log_a = np.log(spread["lc_assertive"])
    assert abs(np.median(log_a) - np.log(base.drivers.lc_assertive_median)) < 0.05
    assert log_a.std() == pytest.approx(0.3, abs=0.03)


def test_bad_demand_composition_is_refused_naming_the_field():
    base = default(ScenarioConfig)
    with pytest.raises(ConfigError, match="scenario.demand.lc_share"):
        _with(base, demand={"lc_share": 1.5})
    with pytest.raises(ConfigError, match="scenario.demand.lc_ramp_fraction"):
        _with(base, demand={"lc_ramp_fraction": 1.2})
    with pytest.raises(ConfigError, match="scenario.demand.lc_window_m"):
        _with(base, demand={"lc_window_m": (300.0, 100.0)})
    with pytest.raises(ConfigError, match="scenario.demand.lc_window_m"):
        _with(base, demand={"lc_window_m": (0.0, base.segment_length + 1)})
    with pytest.raises(ConfigError, match="vtype_attributes.lcAssertive"):
        _with(base, drivers={"vtype_attributes": {"lcAssertive": 1.2}})


class _WarnEveryEgo:
    history_frames = 0

    def __init__(self):
        self.egos = set()

    def step(self, states, egos):
        self.egos.update(egos)
        return {e: WarningDecision(e, True, "front", 20, 1) for e in egos}


@pytest.mark.integration
def test_the_papers_penetration_is_lc_demand_and_its_lc_vehicles_carry_the_warner(tmp_path):
    """Under penetration_as=lc_demand: the realised penetration (equipped LC vehicles / all
    vehicles) rises with p, only LC vehicles by design carry the warner; lane keepers never
    change lanes; mainline LC vehicles change after their point when asked; every driver runs
    with its drawn lcAssertive; the warner is asked only about LC vehicles by design; the arms
    of one penetration and seed share the demand."""
    cl = default(ClosedLoopConfig, measured_min=3.0, penetration_as="lc_demand")
    seen_assertive, x_at_change = {}, {}
    lanes = {}

    def probe(traci, t):
        for vid in traci.vehicle.getIDList():
            if vid not in seen_assertive:
                seen_assertive[vid] = float(traci.vehicle.getParameter(vid, "laneChangeModel.lcAssertive"))
            key = (traci.vehicle.getRoadID(vid), traci.vehicle.getLaneIndex(vid))
            if vid in lanes and lanes[vid][0] == key[0] and lanes[vid][1] != key[1]:
                x_at_change.setdefault(vid, traci.vehicle.getPosition(vid)[0])
            lanes[vid] = key

    runs, assertive = {}, {}
    for p in (0.05, 0.25):
        seen_assertive.clear(), x_at_change.clear(), lanes.clear()
        sim = default(SimConfig, seed=3, warmup_min=1.0, penetration=p)
        runs[p] = run_closed_loop(
            default(ScenarioConfig), sim, cl, None, tmp_path / f"none{p}", progress=False, probe=probe
        )
        assertive[p] = dict(seen_assertive)
    role = dict(zip(runs[0.25].insertions["vehicle"], runs[0.25].insertions["role"]))
    # the mainline's changes of lane (x of the front bumper), run p = 0.25: only the asked
    keepers = {v: x for v, x in x_at_change.items() if role.get(v) == ROLE_KEEP}
    assert not keepers, keepers
    low, high = runs[0.05].summary, runs[0.25].summary
    assert 0 < low["equipped_lc_share"] < high["equipped_lc_share"]
    assert low["lc_share_demand"] == 0.05 and high["lc_share_demand"] == 0.25
    for p, r in runs.items():
        ins, every = r.insertions, r.every
        role = dict(zip(ins["vehicle"], ins["role"]))
        lc = set(every.loc[every["lc"], "vehicle"])
        assert lc and not {v for v in lc if role[v] == ROLE_KEEP}  # keepers keep their lane
        # only LC vehicles by design carry the warner, p of all vehicles (the unit test above)
        assert every.loc[every["lc"], "equipped"].any()
        assert not every.loc[every["vehicle"].map(role) == ROLE_KEEP, "equipped"].any()
        assert (every["equipped"] == (every["equip_draw"] < p)).all()  # the draw decides, as reported
        drawn = dict(zip(ins["vehicle"], ins["lc_assertive"]))
        checked = [v for v in assertive[p] if v in drawn]
        assert len(checked) > 50  # SUMO reports the parameter to 2 decimals
        assert all(assertive[p][v] == pytest.approx(drawn[v], abs=0.006) for v in checked)
    changed = runs[0.25].insertions.query("role == @ROLE_CHANGE").set_index("vehicle")["lc_at_m"]
    moved = {v: x for v, x in x_at_change.items() if v in changed.index}
    assert len(moved) >= 3 and all(x >= changed[v] for v, x in moved.items())
    assert high["lc_requests"] >= high["lc_requests_changed"] > 0
    # a warned arm of the same penetration and seed: same demand, egos only LC vehicles by design
    warner = _WarnEveryEgo()
    sim = default(SimConfig, seed=3, warmup_min=1.0, penetration=0.25)
    warned = run_closed_loop(default(ScenarioConfig), sim, cl, warner, tmp_path / "warned", progress=False)
    cols = ["vehicle", "depart_s", "lane", "speed_factor", "lc_assertive", "role", "lc_at_m"]
    assert warned.insertions[cols].equals(runs[0.25].insertions[cols])
    ego_roles = set(warned.insertions.set_index("vehicle").loc[warned.reactions["vehicle"], "role"])
    assert warned.summary["reactions"] > 0 and ego_roles <= {ROLE_MERGE, ROLE_CHANGE}


@pytest.mark.integration
def test_gap_acceptance_moves_the_merges_braking(tmp_path):
    """Gap acceptance is a lever on LC risk, and which way it acts depends on the traffic. At
    the default demand (near the merge's capacity) drivers who wait for twice the gaps
    (lcAssertive 0.5) hold on to the lane's end and force in there: their LC vehicles' mean max
    DRAC is higher than with every driver at 2 (half the gaps), measured 0.63 / 0.60 vs 0.36 /
    0.36 m/s^2 at seeds 5 / 6, 3 min. (At the earlier overloaded 2600 veh/h mainline the bold
    drivers braked harder: 1.41 vs 0.41 m/s^2, 55 vs 17 hard brakes at seed 5.)"""
    cl = default(ClosedLoopConfig, measured_min=3.0, penetration_as="equipped_share")
    out = {}
    for median in (0.5, 2.0):
        scenario = _with(
            default(ScenarioConfig), drivers={"lc_assertive_median": median, "lc_assertive_log_sd": 0.0}
        )
        sim = default(SimConfig, seed=5, warmup_min=2.0, penetration=0.0)
        out[median] = run_closed_loop(scenario, sim, cl, None, tmp_path / f"a{median}", progress=False)
    timid, bold = out[0.5], out[2.0]
    assert bold.per_vehicle["max_drac"].mean() < 0.75 * timid.per_vehicle["max_drac"].mean()


def test_the_merge_is_the_active_bottleneck(tmp_path):
    """At the default demand the queue stands in the merge area (160-300 m) and the traffic past
    the lane end discharges freely (the edge past the segment runs at mainline speed); without
    the ramp's demand the mainline flows through at speed. Measured at seed 7 (5 + 3 min): mean
    speed 7.3-8.2 m/s in the 40-m bands of 160-320 m, 16.2-19.4 beyond 320 m, 20.3-21.0 m/s
    everywhere without the ramp (the 30-min recording: 3.0-6.9 m/s at 80-280 m)."""
    cl = default(ClosedLoopConfig, measured_min=3.0, penetration_as="equipped_share")
    sim = default(SimConfig, seed=7, warmup_min=5.0, penetration=0.0)
    end = default(ScenarioConfig).segment_length
    speeds = {}

    def probe(traci, t):
        if t < sim.warmup_min * 60:
            return
        for vid in traci.vehicle.getIDList():
            x = traci.vehicle.getPosition(vid)[0]
            if 0.0 <= x < end:
                speeds.setdefault(int(x // 40) * 40, []).append(traci.vehicle.getSpeed(vid))

    band = {}
    for ramp in (900.0, 0.0):
        speeds.clear()
        scenario = _with(default(ScenarioConfig), demand={"ramp_veh_h": ramp})
        run_closed_loop(scenario, sim, cl, None, tmp_path / f"r{ramp}", progress=False, probe=probe)
        band[ramp] = {x: float(np.mean(v)) for x, v in speeds.items()}
    merge_area = [band[900.0][x] for x in (160, 200, 240, 280)]
    past_lane_end = [band[900.0][x] for x in (320, 360, 400)]
    assert max(merge_area) < 10.0 and min(past_lane_end) > 14.0, band[900.0]
    assert min(band[0.0].values()) > 18.0, band[0.0]
